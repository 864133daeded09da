//! Two hosts as two network namespaces joined by a veth pair (10.x addresses on the veth only),
//! a gateway binary in each: states and commands cross; the link cut for 0.5 s in the kernel
//! (B's veth down: every packet either way dropped, as netem's loss 100 % does) and the states
//! flow again after it, in order; with `tc netem` (where the kernel has it) a 1 ms delay each way
//! lengthens the round trip. Needs root and network namespaces, so it is ignored by default and
//! `.ci/run` runs it with `--run-ignored`; once run, it fails, naming the command that failed,
//! if it cannot set them up (the netem delay alone stays optional: skipped with the reason
//! where the kernel lacks `sch_netem`). Everything it sets up is torn down on every exit, a hard
//! timeout included.

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use xneck_runtime::ipc::{Inlet, Outlet, RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

/// Every wait gives up after this long.
const PATIENCE: Duration = Duration::from_secs(10);
/// The whole test ends (torn down, failed) after this long, whatever it is waiting for.
const HARD_TIMEOUT: Duration = Duration::from_secs(120);
/// Round trips per measurement.
const ROUNDS: usize = 300;

/// `cmd args...`; its error output if it fails.
fn sh(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0]).args(&args[1..]).output().map_err(|e| format!("{}: {e}", args[0]))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("{}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// The namespaces, the veth pair and the gateway processes; removed on drop (and by the hard
/// timeout's thread).
struct Net {
    namespaces: [String; 2],
    veths: [String; 2],
    gateways: Arc<Mutex<Vec<Child>>>,
}

impl Net {
    /// Two namespaces `xnk-<pid>-a/b` joined by `xv<pid>a/b` with 10.213.<n>.1 and .2.
    fn new() -> Result<Self, String> {
        let pid = std::process::id();
        let net = Self {
            namespaces: [format!("xnk-{pid}-a"), format!("xnk-{pid}-b")],
            veths: [format!("xv{pid}a"), format!("xv{pid}b")],
            gateways: Arc::default(),
        };
        for ns in &net.namespaces {
            sh(&["ip", "netns", "add", ns])?;
        }
        let [a, b] = &net.veths;
        sh(&["ip", "link", "add", a, "type", "veth", "peer", "name", b])?;
        for ((ns, veth), address) in net.namespaces.iter().zip(&net.veths).zip(net.addresses()) {
            sh(&["ip", "link", "set", veth, "netns", ns])?;
            sh(&["ip", "-n", ns, "addr", "add", &format!("{address}/30"), "dev", veth])?;
            sh(&["ip", "-n", ns, "link", "set", veth, "up"])?;
            sh(&["ip", "-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(net)
    }

    fn addresses(&self) -> [String; 2] {
        let n = std::process::id() % 250;
        [format!("10.213.{n}.1"), format!("10.213.{n}.2")]
    }

    /// `tc qdisc <verb> dev <veth> root netem <netem...>` on both ends.
    fn netem(&self, verb: &str, netem: &[&str]) -> Result<(), String> {
        for (ns, veth) in self.namespaces.iter().zip(&self.veths) {
            let mut args = vec!["ip", "netns", "exec", ns, "tc", "qdisc", verb, "dev", veth, "root", "netem"];
            args.extend_from_slice(netem);
            sh(&args)?;
        }
        Ok(())
    }

    /// Host B's end of the veth pair `up` or `down` (down: the pair has no carrier, the kernel
    /// drops what either end sends).
    fn link(&self, state: &str) {
        sh(&["ip", "-n", &self.namespaces[1], "link", "set", &self.veths[1], state]).unwrap();
    }

    /// The gateway binary in namespace `i` with `settings`.
    fn spawn_gateway(&self, i: usize, dir: &std::path::Path, settings: &str) {
        let file = dir.join(format!("gateway-{i}.toml"));
        std::fs::write(&file, settings).unwrap();
        // `ip netns exec` execs the command: the child's pid is the gateway's.
        let child = Command::new("ip")
            .args(["netns", "exec", &self.namespaces[i], env!("CARGO_BIN_EXE_xneck-gateway")])
            .args(["--config", file.to_str().unwrap()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        self.gateways.lock().unwrap().push(child);
    }

    /// SIGTERM to every gateway; their exit statuses and output.
    fn stop_gateways(&self) -> Vec<(std::process::ExitStatus, String)> {
        let mut children = std::mem::take(&mut *self.gateways.lock().unwrap());
        for child in &children {
            let pid = nix::unistd::Pid::from_raw(child.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        }
        let give_up = Instant::now() + PATIENCE;
        children
            .iter_mut()
            .map(|child| {
                let status = loop {
                    if let Some(status) = child.try_wait().unwrap() {
                        break status;
                    }
                    if Instant::now() > give_up {
                        let _ = child.kill();
                        break child.wait().unwrap();
                    }
                    std::thread::sleep(Duration::from_millis(10));
                };
                let mut out = String::new();
                child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
                child.stderr.take().unwrap().read_to_string(&mut out).unwrap();
                (status, out)
            })
            .collect()
    }

    fn teardown(namespaces: &[String; 2], gateways: &Mutex<Vec<Child>>) {
        for child in gateways.lock().unwrap_or_else(|e| e.into_inner()).iter_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
        // Deleting a namespace deletes the veth end inside it, and with it the pair.
        for ns in namespaces {
            let _ = sh(&["ip", "netns", "del", ns]);
        }
    }

    /// Tears everything down and fails the test process after `HARD_TIMEOUT` unless `done`.
    fn hard_timeout(&self, done: Arc<AtomicBool>) {
        let (namespaces, gateways) = (self.namespaces.clone(), self.gateways.clone());
        std::thread::spawn(move || {
            let give_up = Instant::now() + HARD_TIMEOUT;
            while Instant::now() < give_up {
                if done.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            Net::teardown(&namespaces, &gateways);
            eprintln!("netns test: hard timeout of {HARD_TIMEOUT:?}, torn down");
            std::process::exit(1);
        });
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        Net::teardown(&self.namespaces, &self.gateways);
    }
}

fn state(seq: u64) -> JointState {
    JointState::new(seq, seq as f64 * 1e-3, &[0.1, -0.2], &[0.0, 1.0], [20.0, 10.0])
}

fn answer(state: &JointState) -> TensionCommand {
    TensionCommand {
        seq: state.seq,
        state_seq: state.seq,
        state_stamp_ns: state.publish_stamp_ns,
        publish_stamp_ns: 0,
        tension_n: [20.0, 10.0],
        q_rad: 0.0,
        q_d_rad: 0.0,
        flags: 0,
        reserved: 0,
    }
}

/// Host A's side of a ping-pong: a state out, the command answering it back.
struct Asker {
    states: Outlet<JointState>,
    commands: Inlet<TensionCommand>,
    next_seq: u64,
}

impl Asker {
    /// One round trip; `None` if no answer within `timeout`.
    fn round_trip(&mut self, timeout: Duration) -> Option<Duration> {
        let seq = self.next_seq;
        self.next_seq += 1;
        let sent = Instant::now();
        self.states.send(state(seq)).unwrap();
        loop {
            let answer = self.commands.receive_within(timeout).unwrap()?;
            if answer.state_seq == seq {
                return Some(sent.elapsed());
            }
        }
    }

    /// The median of `ROUNDS` round trips (after 20 to warm up).
    fn p50(&mut self) -> Duration {
        let mut times: Vec<Duration> = (0..ROUNDS + 20)
            .map(|_| self.round_trip(PATIENCE).expect("an answer across the namespaces"))
            .collect();
        let mut times = times.split_off(20);
        times.sort();
        times[times.len() / 2]
    }
}

#[test]
#[ignore = "needs root and network namespaces: .ci/run runs it with --run-ignored"]
fn gateways_in_two_network_namespaces_forward_survive_a_cut_and_feel_netem() {
    let net = Net::new().unwrap_or_else(|e| {
        panic!(
            "cannot set up two network namespaces joined by a veth pair (this test needs root and \
             network namespaces; it is ignored unless asked for): {e}"
        )
    });
    let done = Arc::new(AtomicBool::new(false));
    net.hard_timeout(done.clone());
    let run_id = format!("gw-netns-{}", std::process::id());
    let dir = std::env::temp_dir().join(&run_id);
    std::fs::create_dir_all(&dir).unwrap();
    let run_a = RunServices::new(&run_id).unwrap().in_domain(Some("ns-a")).unwrap();
    let run_b = run_a.clone().in_domain(Some("ns-b")).unwrap();
    let endpoint = format!("tcp/{}:7447", net.addresses()[0]);
    {
        let plant = RunNode::new(&run_a, "plant").unwrap();
        let mut asker = Asker {
            states: plant.outlet::<JointState>(&run_a.joint_state()).unwrap(),
            commands: plant
                .inlet::<TensionCommand>(&run_a.tension_command(), CONTROL_BUFFER, WaitStrategy::Event)
                .unwrap(),
            next_seq: 0,
        };
        net.spawn_gateway(
            0,
            &dir,
            &format!(
                "run_id = \"{run_id}\"\nipc_domain = \"ns-a\"\nexport = [\"joint-state\"]\nimport = [\"tension-command\"]\nlisten = [\"{endpoint}\"]\n"
            ),
        );
        net.spawn_gateway(
            1,
            &dir,
            &format!(
                "run_id = \"{run_id}\"\nipc_domain = \"ns-b\"\nexport = [\"tension-command\"]\nimport = [\"joint-state\"]\nconnect = [\"{endpoint}\"]\n"
            ),
        );
        // Host B's controller answers every state until told to stop; it records the states it saw.
        let answering = Arc::new(AtomicBool::new(true));
        let seen = Arc::new(Mutex::new(Vec::<u64>::new()));
        let answerer = {
            let (run_b, answering, seen) = (run_b.clone(), answering.clone(), seen.clone());
            std::thread::spawn(move || {
                let node = RunNode::new(&run_b, "controller").unwrap();
                let states = node
                    .inlet::<JointState>(&run_b.joint_state(), CONTROL_BUFFER, WaitStrategy::Event)
                    .unwrap();
                let commands = node.outlet::<TensionCommand>(&run_b.tension_command()).unwrap();
                while answering.load(Ordering::Relaxed) {
                    let Some(s) = states.receive_within(Duration::from_millis(50)).unwrap() else { continue };
                    seen.lock().unwrap().push(s.seq);
                    commands.send(answer(&s)).unwrap();
                }
            })
        };
        let give_up = Instant::now() + PATIENCE;
        while asker.states.readers() == 0 || asker.commands.writers() == 0 {
            assert!(Instant::now() < give_up, "the gateways' ports within {PATIENCE:?}");
            std::thread::sleep(Duration::from_millis(1));
        }
        // The first states may go out before the link is up: ask until one is answered.
        let give_up = Instant::now() + PATIENCE;
        while asker.round_trip(Duration::from_millis(100)).is_none() {
            assert!(Instant::now() < give_up, "no answer across the namespaces within {PATIENCE:?}");
        }
        let plain = asker.p50();
        println!("round trip p50 over the veth, no netem: {plain:?}");

        // A state every ms; the link cut for 0.5 s in the middle.
        let period = Duration::from_millis(1);
        let send_for = |asker: &mut Asker, time: Duration| {
            let first = asker.next_seq;
            let end = Instant::now() + time;
            while Instant::now() < end {
                asker.states.send(state(asker.next_seq)).unwrap();
                asker.next_seq += 1;
                std::thread::sleep(period);
            }
            first..asker.next_seq
        };
        send_for(&mut asker, Duration::from_millis(200));
        net.link("down");
        let cut = send_for(&mut asker, Duration::from_millis(500));
        net.link("up");
        let after = send_for(&mut asker, Duration::from_millis(200)).start;
        let give_up = Instant::now() + PATIENCE;
        while !seen.lock().unwrap().iter().any(|&s| s >= after) {
            assert!(Instant::now() < give_up, "no state sent after the cut arrived within {PATIENCE:?}");
            asker.states.send(state(asker.next_seq)).unwrap();
            asker.next_seq += 1;
            std::thread::sleep(period);
        }
        {
            let seen = seen.lock().unwrap();
            assert!(seen.windows(2).all(|w| w[0] < w[1]), "states arrived out of order");
            let arrived = seen.iter().filter(|s| cut.contains(s)).count();
            println!(
                "link down for 0.5 s: {} of {} states sent during the cut arrived after it",
                arrived,
                cut.end - cut.start
            );
        }
        // Answers flow again, at the veth's round trip.
        let give_up = Instant::now() + PATIENCE;
        while asker.round_trip(Duration::from_millis(100)).is_none() {
            assert!(Instant::now() < give_up, "no answer after the cut within {PATIENCE:?}");
        }
        println!("round trip p50 after the cut: {:?}", asker.p50());

        match net.netem("add", &["delay", "1ms"]) {
            Err(e) => println!("skipped the netem delay: {e}"),
            Ok(()) => {
                let delayed = asker.p50();
                println!("round trip p50 with netem delay 1ms each way: {delayed:?}");
                assert!(delayed >= plain + Duration::from_micros(1500), "{plain:?} -> {delayed:?}");
            }
        }
        answering.store(false, Ordering::Relaxed);
        answerer.join().unwrap();
    }
    for (status, out) in net.stop_gateways() {
        assert!(status.success(), "gateway: {status}, {out}");
    }
    done.store(true, Ordering::Relaxed);
    drop(net);
    std::fs::remove_dir_all(dir).unwrap();
    assert_eq!(finish_run(&run_a), Vec::<std::path::PathBuf>::new());
    assert_eq!(finish_run(&run_b), Vec::<std::path::PathBuf>::new());
}
