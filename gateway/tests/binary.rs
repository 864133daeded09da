//! The `xneck-gateway` binary: two of them (two iceoryx2 domains of one run, loopback TCP) forward
//! states, end on SIGTERM with a clean exit, print their report as one JSON line (with what their
//! stream threads got of the real-time settings) and leave no shared memory.

use std::io::Read;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::JointState;
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

const PATIENCE: Duration = Duration::from_secs(10);

fn spawn_gateway(dir: &std::path::Path, name: &str, settings: &str) -> Child {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, settings).unwrap();
    Command::new(env!("CARGO_BIN_EXE_xneck-gateway"))
        .args(["--config", file.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// SIGTERM, then the exit status and stdout (killed if it does not exit within `PATIENCE`).
fn terminate(mut child: Child) -> (std::process::ExitStatus, String) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let give_up = Instant::now() + PATIENCE;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > give_up {
            child.kill().unwrap();
            panic!("the gateway did not exit within {PATIENCE:?} of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut out = String::new();
    child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    (status, out)
}

/// A thread of a process: its name, scheduling policy (0 normal, 1 FIFO), real-time priority and
/// allowed CPUs (`/proc/PID/task/TID`).
#[derive(Debug)]
struct ThreadInfo {
    tid: u32,
    name: String,
    policy: u32,
    priority: u32,
    cpus: String,
}

fn threads(pid: u32) -> Vec<ThreadInfo> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).unwrap();
    tasks
        .flatten()
        .filter_map(|task| {
            let dir = task.path();
            let tid = task.file_name().to_str()?.parse().ok()?;
            let name = std::fs::read_to_string(dir.join("comm")).ok()?.trim().to_string();
            let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
            // Fields after the name's closing parenthesis, from field 3 (state) on.
            let fields: Vec<&str> = stat[stat.rfind(')')? + 2..].split(' ').collect();
            let status = std::fs::read_to_string(dir.join("status")).ok()?;
            let cpus = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?.trim().to_string();
            Some(ThreadInfo {
                tid,
                name,
                priority: fields[37].parse().ok()?,
                policy: fields[38].parse().ok()?,
                cpus,
            })
        })
        .collect()
}

/// Zenoh's runtime threads (`app-0`, `net-0`, `rx-0`, ...: zenoh-runtime names them after their
/// runtime) got `zenoh_realtime` — CPU 1, and FIFO 10 where the report says it was granted —;
/// the gateway's main thread did not.
fn check_zenoh_threads(report: &serde_json::Value, pid: u32, threads: &[ThreadInfo]) {
    let is_zenoh = |name: &str| {
        name.split_once('-').is_some_and(|(runtime, n)| {
            ["app", "acc", "tx", "rx", "net"].contains(&runtime) && n.parse::<u32>().is_ok()
        })
    };
    let zenoh: Vec<&ThreadInfo> = threads.iter().filter(|t| is_zenoh(&t.name)).collect();
    assert!(!zenoh.is_empty(), "no Zenoh runtime thread among {threads:?}");
    let granted = &report["zenoh_realtime"];
    assert_eq!(granted["cpu"], 1, "{report}");
    let fifo = granted["fifo_priority"] == 10;
    assert!(fifo || granted["warnings"].as_array().is_some_and(|w| !w.is_empty()), "{report}");
    for t in &zenoh {
        assert_eq!(t.cpus, "1", "{t:?}");
        if fifo {
            assert_eq!((t.policy, t.priority), (1, 10), "{t:?}");
        }
    }
    let main = threads.iter().find(|t| t.tid == pid).expect("the main thread");
    assert!(main.policy == 0 && main.cpus != "1", "the main thread kept the normal scheduler: {main:?}");
}

#[test]
fn two_gateway_processes_forward_and_end_cleanly_on_sigterm() {
    let run_id = format!("gw-bin-{}", std::process::id());
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = std::env::temp_dir().join(&run_id);
    std::fs::create_dir_all(&dir).unwrap();
    let run_a = RunServices::new(&run_id).unwrap().in_domain(Some("a")).unwrap();
    let run_b = run_a.clone().in_domain(Some("b")).unwrap();
    let states = 20u64;
    let (a, b, threads_a) = {
        let node_a = RunNode::new(&run_a, "plant").unwrap();
        let outlet = node_a.outlet::<JointState>(&run_a.joint_state()).unwrap();
        let node_b = RunNode::new(&run_b, "controller").unwrap();
        let inlet =
            node_b.inlet::<JointState>(&run_b.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let a = spawn_gateway(
            &dir,
            "a",
            &format!(
                // lossless_loop: every state must cross (the real-time default may drop one).
                "run_id = \"{run_id}\"\nipc_domain = \"a\"\nexport = [\"joint-state\"]\nlisten = [\"tcp/127.0.0.1:{port}\"]\nlossless_loop = true\nzenoh_realtime = {{ cpu = 1, fifo_priority = 10 }}\n"
            ),
        );
        let b = spawn_gateway(
            &dir,
            "b",
            &format!(
                "run_id = \"{run_id}\"\nipc_domain = \"b\"\nimport = [\"joint-state\"]\nconnect = [\"tcp/127.0.0.1:{port}\"]\nrealtime = {{ cpu = 0 }}\n"
            ),
        );
        let give_up = Instant::now() + PATIENCE;
        while outlet.readers() == 0 || inlet.writers() == 0 {
            assert!(Instant::now() < give_up, "the gateways' ports within {PATIENCE:?}");
            std::thread::sleep(Duration::from_millis(1));
        }
        for seq in 0..states {
            let sent = JointState::new(seq, seq as f64, &[0.5, -0.5], &[0.0, 1.0], [20.0, 10.0]);
            outlet.send(sent).unwrap();
            assert_eq!(inlet.receive_within(PATIENCE).unwrap(), Some(sent), "state {seq}");
        }
        let threads_a = (a.id(), threads(a.id()));
        (terminate(a), terminate(b), threads_a)
    };
    for (name, (status, out), direction) in [("a", a, "export"), ("b", b, "import")] {
        assert!(status.success(), "gateway {name}: {status}, {out}");
        let report: serde_json::Value =
            serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"));
        assert_eq!(report["ended_by"], "stop request", "{report}");
        assert_eq!(report["ipc_domain"], name, "{report}");
        let stream = &report["streams"][0];
        assert_eq!(
            (stream["direction"].as_str(), stream["forwarded"].as_u64()),
            (Some(direction), Some(states))
        );
        // b's stream thread asked to be pinned to CPU 0 (no privilege needed); a asked nothing.
        let pinned = if name == "b" { serde_json::json!(0) } else { serde_json::Value::Null };
        assert_eq!(report["realtime"]["cpu"], pinned, "{report}");
        assert_eq!(report["realtime"]["warnings"], serde_json::json!([]), "{report}");
        if name == "a" {
            check_zenoh_threads(&report, threads_a.0, &threads_a.1);
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
    assert_eq!(finish_run(&run_a), Vec::<std::path::PathBuf>::new());
    assert_eq!(finish_run(&run_b), Vec::<std::path::PathBuf>::new());
}
