//! `xneck run` of an experiment with `[hosts]`: every host's part on this machine, each in its
//! own iceoryx2 domain, joined only by the hosts' `xneck-gateway` processes over loopback TCP.
//! Lockstep across the gateways equals the in-process run bit for bit; real time at 1 kHz
//! completes with its round trip recorded; a gateway killed mid-run ends the run with the
//! gateway named, the record complete to the end and no shared memory left on either host; a
//! controller killed on its own host (each host's part by its own launcher) is named by the
//! plant's host; a watcher on a third host sees the loop and serves it to a Foxglove client; a
//! link delayed 1 ms each way makes every answer late and the summary says why; a link cut for
//! 0.5 s trips the plant's watchdog and the run recovers.

#[path = "../../launcher/tests/support/foxglove_client.rs"]
mod foxglove_client;
#[path = "support/relay.rs"]
mod relay;

use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use xneck_run::experiment::Experiment;
use xneck_run::params::RoleParams;
use xneck_run::supervisor::{ProcessReport, RunOutcome, RunSummary};
use xneck_runtime::control::FaultCause;
use xneck_runtime::gateway::{Direction, Stream};
use xneck_runtime::messages::ProcessRole;
use xneck_tests::{binary, unique_run_id, wait_or_kill, wait_with_timeout};

/// `experiments/<file>` named after the test (the launcher's run id adds its pid), its hosts
/// (those of `split_controller.toml` when it has none) linked on a free loopback port.
fn split_experiment(file: &str, tag: &str, edit: impl FnOnce(&mut toml::Table)) -> String {
    let read = |file: &str| -> toml::Table {
        let path = format!("{}/../experiments/{file}", env!("CARGO_MANIFEST_DIR"));
        std::fs::read_to_string(path).unwrap().parse().unwrap()
    };
    let mut doc = read(file);
    if !doc.contains_key("hosts") {
        doc.insert("hosts".into(), read("split_controller.toml")["hosts"].clone());
    }
    doc["name"] = toml::Value::String(tag.to_string());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = toml::Value::Array(vec![format!("tcp/127.0.0.1:{port}").into()]);
    let hosts = doc["hosts"].as_table_mut().unwrap();
    hosts["robot"].as_table_mut().unwrap().insert("listen".into(), endpoint.clone());
    hosts["rt-pc"].as_table_mut().unwrap().insert("connect".into(), endpoint);
    edit(&mut doc);
    doc.to_string()
}

/// Starts `xneck run --json` of `experiment` in a fresh directory, the gateway built beside this
/// test; returns the child and the directory.
fn start(experiment: &str, tag: &str) -> (Child, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(unique_run_id(tag));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("experiment.toml");
    std::fs::write(&file, experiment).unwrap();
    let child = Command::new(binary("xneck"))
        .args(["run", "--json", file.to_str().unwrap(), "--results", dir.to_str().unwrap()])
        .args(["--gateway", env!("CARGO_BIN_EXE_xneck-gateway")])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    (child, dir)
}

/// Waits for the run (hard limit) and reads its summary from stdout.
fn finish(mut child: Child, dir: std::path::PathBuf) -> RunSummary {
    wait_with_timeout(&mut child, Duration::from_secs(240), "xneck run");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    let summary: RunSummary = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    std::fs::remove_dir_all(dir).unwrap();
    summary
}

/// The record has every state the plant published, with no gap.
fn assert_every_state_recorded(summary: &RunSummary) {
    let record = summary.record.as_ref().expect("the plant's host records");
    let ProcessReport::Plant(plant) = process(summary, ProcessRole::Plant, "robot") else { panic!() };
    let states = &record.streams["joint_state"];
    assert_eq!((states.samples, states.missing), (plant.states_published, 0), "{summary:?}");
}

fn process(summary: &RunSummary, role: ProcessRole, host: &str) -> ProcessReport {
    let p = summary
        .processes
        .iter()
        .find(|p| p.name == role && p.host.as_deref() == Some(host))
        .unwrap_or_else(|| panic!("no {role} on {host}: {summary:?}"));
    p.report.clone().unwrap_or_else(|| panic!("the {role} on {host} printed no report: {summary:?}"))
}

/// Both hosts ran, both gateways ended on the run's stop having refused nothing, every state is
/// in the record, nothing left, and every command the record misses is one a gateway counted
/// as lost, by cause (on a busy machine a real-time loop stream may lose one).
fn check_split(summary: &RunSummary) {
    let record = summary.record.as_ref().expect("the plant's host records");
    let gateway = |host| match process(summary, ProcessRole::Gateway, host) {
        ProcessReport::Gateway(report) => report,
        _ => panic!("not a gateway's report"),
    };
    let counted: u64 = [("rt-pc", Direction::Export), ("robot", Direction::Import)]
        .iter()
        .filter_map(|&(host, direction)| {
            let report = gateway(host);
            let stream = report.stream(Stream::TensionCommand).filter(|s| s.direction == direction)?;
            Some(stream.dropped.total())
        })
        .sum();
    assert_eq!(record.streams["tension_command"].missing, counted, "{summary:?}");
    check_hosts(summary);
}

/// As [`check_split`], with no sample lost anywhere (lockstep: the gateways block, never drop).
fn check_split_lossless(summary: &RunSummary) {
    check_split(summary);
    for host in ["robot", "rt-pc"] {
        let ProcessReport::Gateway(report) = process(summary, ProcessRole::Gateway, host) else { panic!() };
        assert!(report.streams.iter().all(|s| s.dropped.total() == 0), "{report:?}");
    }
}

/// Both hosts ran, both gateways ended on the run's stop having refused nothing and forwarded
/// their exports, every state is in the record, nothing left.
fn check_hosts(summary: &RunSummary) {
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary:?}");
    assert_every_state_recorded(summary);
    assert!(summary.leftover_files.is_empty(), "{summary:?}");
    assert_eq!(summary.hosts, ["robot", "rt-pc"]);
    for (host, exported) in [("robot", Stream::JointState), ("rt-pc", Stream::TensionCommand)] {
        let ProcessReport::Gateway(report) = process(summary, ProcessRole::Gateway, host) else {
            panic!("not a gateway's report")
        };
        assert_eq!(report.ended_by, "the run's stop", "{report:?}");
        assert!(report.stream(exported).is_some_and(|s| s.forwarded > 0), "{report:?}");
        assert!(report.streams.iter().all(|s| s.refused.total() == 0), "{report:?}");
    }
    assert!(matches!(process(summary, ProcessRole::Controller, "rt-pc"), ProcessReport::Controller(_)));
}

#[test]
fn lockstep_across_the_gateways_equals_the_in_process_run() {
    let text = split_experiment("split_controller_lockstep.toml", "split-ls", |_| {});
    let offline = Experiment::from_toml(&text).unwrap().offline(&RoleParams::default()).unwrap();
    let (child, dir) = start(&text, "split-ls");
    let summary = finish(child, dir);
    check_split_lossless(&summary);
    assert!(summary.record_complete, "lockstep loses nothing: {summary:?}");
    let ProcessReport::Plant(plant) = process(&summary, ProcessRole::Plant, "robot") else { panic!() };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&plant.final_alpha_rad), bits(&offline.final_alpha_rad), "split run vs in-process");
    let ProcessReport::Controller(controller) = process(&summary, ProcessRole::Controller, "rt-pc") else {
        panic!()
    };
    assert_eq!(controller.reference_misses, 0);
}

#[test]
fn real_time_at_1_khz_across_the_gateways_completes_with_its_round_trip() {
    let text = split_experiment("split_controller.toml", "split-rt", |doc| {
        doc["plant"].as_table_mut().unwrap().insert("duration_s".into(), 2.0.into());
    });
    let (child, dir) = start(&text, "split-rt");
    let summary = finish(child, dir);
    check_split(&summary);
    let record = summary.record.as_ref().unwrap();
    let rt = record.round_trip.at_plant.as_ref().expect("a real-time run times its round trip");
    let commands = &record.streams["tension_command"];
    eprintln!(
        "split real time 1 kHz: round trip p50 {:.1} us, p99.9 {:.1} us, max {:.1} us; deadline misses {} of {} \
         states; commands recorded {}, missing {}",
        rt.p50_us,
        rt.p999_us,
        rt.max_us,
        record.deadline_misses,
        record.streams["joint_state"].samples,
        commands.samples,
        commands.missing
    );
    assert!(rt.p50_us > 0.0 && rt.p999_us >= rt.p50_us);
}

/// The pid of the process (a gateway, a role) whose settings file is `config`, once it runs.
fn pid_of(config: &std::path::Path, give_up: Instant) -> i32 {
    loop {
        for entry in std::fs::read_dir("/proc").unwrap().flatten() {
            let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
            let cmdline = String::from_utf8_lossy(&cmdline);
            if cmdline.contains("--config") && cmdline.contains(config.to_str().unwrap()) {
                return entry.file_name().to_str().unwrap().parse().unwrap();
            }
        }
        assert!(Instant::now() < give_up, "no process runs with {}", config.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until the plant of the run in `run_dir` started, then a second more: mid-run.
fn wait_mid_run(run_dir: &std::path::Path, give_up: Instant) {
    while !std::fs::read_to_string(run_dir.join("logs/plant.jsonl")).is_ok_and(|t| t.contains("\"start\"")) {
        assert!(Instant::now() < give_up, "the run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_secs(1));
}

/// The run directory of experiment `name` under `dir`, once the launcher has its run id and
/// has written the hosts' gateway settings.
fn run_dir_of(dir: &std::path::Path, name: &str, give_up: Instant) -> std::path::PathBuf {
    loop {
        let found = std::fs::read_dir(dir).unwrap().flatten().find(|e| {
            e.file_name().to_string_lossy().starts_with(name) && e.path().join("gateway-rt-pc.toml").is_file()
        });
        if let Some(entry) = found {
            return entry.path();
        }
        assert!(Instant::now() < give_up, "no run directory in {}", dir.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `experiments/split_controller.toml` at `rate_hz` for `duration_s`, rt-pc reaching robot
/// through a relay that delays each direction by `delay`.
fn relayed_experiment(tag: &str, rate_hz: f64, duration_s: f64, delay: Duration) -> (String, relay::Relay) {
    let mut relay = None;
    let text = split_experiment("split_controller.toml", tag, |doc| {
        doc["plant"].as_table_mut().unwrap().insert("duration_s".into(), duration_s.into());
        for role in ["plant", "controller"] {
            doc[role].as_table_mut().unwrap().insert("rate_hz".into(), rate_hz.into());
        }
        let hosts = doc["hosts"].as_table_mut().unwrap();
        let listen =
            hosts["robot"]["listen"][0].as_str().unwrap().trim_start_matches("tcp/").parse().unwrap();
        let started = relay::Relay::start(listen, delay);
        let endpoint = toml::Value::Array(vec![started.endpoint.clone().into()]);
        hosts["rt-pc"].as_table_mut().unwrap().insert("connect".into(), endpoint);
        relay = Some(started);
    });
    (text, relay.unwrap())
}

#[test]
fn a_0_2_ms_delay_each_way_shows_in_the_round_trip_and_loses_nothing_uncounted() {
    let (text, _relay) = relayed_experiment("split-delay-200us", 1000.0, 2.0, Duration::from_micros(200));
    let (child, dir) = start(&text, "split-delay-200us");
    let human = dir.clone();
    let summary = finish(child, dir);
    check_split(&summary);
    let record = summary.record.as_ref().unwrap();
    let rt = record.round_trip.at_plant.as_ref().expect("a real-time run times its round trip");
    eprintln!(
        "0.2 ms each way at 1 kHz: round trip p50 {:.1} us, p99.9 {:.1} us; deadline misses {} of {} states\n{}",
        rt.p50_us,
        rt.p999_us,
        record.deadline_misses,
        record.streams["joint_state"].samples,
        summary.human(&human)
    );
    // The relay holds each direction 0.2 ms: the round trip carries both (a behaviour check).
    assert!(rt.p50_us >= 400.0, "the relay adds 0.4 ms: {rt:?}");
}

#[test]
fn a_1_ms_delay_each_way_makes_every_answer_late_and_the_summary_says_why() {
    let (text, _relay) = relayed_experiment("split-delay", 1000.0, 2.0, Duration::from_millis(1));
    let (child, dir) = start(&text, "split-delay");
    let human = dir.clone();
    let summary = finish(child, dir);
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary:?}");
    assert_every_state_recorded(&summary);
    assert!(summary.leftover_files.is_empty(), "{summary:?}");
    let ProcessReport::Plant(plant) = process(&summary, ProcessRole::Plant, "robot") else { panic!() };
    let (p50, max) = (plant.late_round_trip_p50_us.unwrap(), plant.late_round_trip_max_us.unwrap());
    eprintln!(
        "1 ms each way at 1 kHz: late answers {} (round trip p50 {p50:.0} us, max {max:.0} us), deadline \
         misses {} of {} ticks, commands applied {}, safe-mode ticks {}",
        plant.late_answers,
        plant.deadline_misses,
        plant.states_published - 1,
        plant.commands_applied,
        plant.safe_mode_ticks
    );
    // 2 ms added to a round trip that must end within the 1 ms period: no answer but the first
    // (tick 0 waits for it) is on time, so the watchdog keeps the safe tensions on. A plant
    // that itself wakes more than 2 ms late (tests run in parallel on two cores) can still find
    // an answer in time: at most 1 % of the ticks.
    let ticks = plant.states_published - 1;
    assert!(p50 >= 2000.0, "the relay adds 2 ms: {plant:?}");
    assert!(plant.commands_applied >= 1 && plant.commands_applied * 100 <= ticks, "{plant:?}");
    assert_eq!(plant.deadline_misses + plant.commands_applied, ticks, "{plant:?}");
    assert!(plant.late_answers > plant.deadline_misses / 2, "{plant:?}");
    assert!(plant.watchdog_trips >= 1, "{plant:?}");
    assert!(plant.safe_mode_ticks * 10 >= ticks * 9, "{plant:?}");
    let text = summary.human(&human);
    assert!(text.contains("too slow for this rate"), "{text}");
}

#[test]
fn a_half_second_cut_of_the_link_trips_the_watchdog_and_the_run_recovers() {
    // 500 Hz: this 2-core VM's split loop (two gateways, five processes) often needs more than a
    // millisecond without a relay; the cut, not that, is under test.
    let (text, relay) = relayed_experiment("split-cut", 500.0, 3.0, Duration::ZERO);
    let (child, dir) = start(&text, "split-cut");
    let give_up = Instant::now() + Duration::from_secs(60);
    let run_dir = run_dir_of(&dir, "split-cut", give_up);
    wait_mid_run(&run_dir, give_up);
    relay.cut(Duration::from_millis(500));
    let summary = finish(child, dir);
    // Every command the record misses is one a gateway counted, by cause.
    check_split(&summary);
    let ProcessReport::Plant(plant) = process(&summary, ProcessRole::Plant, "robot") else { panic!() };
    let text = summary.human(std::path::Path::new("."));
    let losses = text.lines().find(|l| l.starts_with("gateway losses")).unwrap_or_default();
    eprintln!(
        "0.5 s cut at 500 Hz: {losses}; watchdog trips {}, recoveries {}, safe-mode ticks {}, deadline misses {}, late \
         answers {}, first fault at state {:?}",
        plant.watchdog_trips,
        plant.watchdog_recoveries,
        plant.safe_mode_ticks,
        plant.deadline_misses,
        plant.late_answers,
        plant.first_fault_seq
    );
    assert!(plant.watchdog_trips >= 1 && plant.watchdog_recoveries >= 1, "{plant:?}");
    // The watchdog trips after 50 missed periods of the 250 cut ones, and the loop answers again
    // once the held bytes are delivered.
    assert!(plant.safe_mode_ticks >= 180, "{plant:?}");
    assert!(plant.commands_applied > 750, "the loop ran on its commands before and after: {plant:?}");
}

#[test]
fn a_killed_gateway_ends_the_run_naming_it_and_leaves_nothing() {
    let text = split_experiment("split_controller.toml", "split-kill", |_| {});
    let (child, dir) = start(&text, "split-kill");
    let name = text.lines().find_map(|l| l.strip_prefix("name = ")).unwrap().trim_matches('"').to_string();
    let give_up = Instant::now() + Duration::from_secs(60);
    let run_dir = run_dir_of(&dir, &name, give_up);
    let pid = pid_of(&run_dir.join("gateway-rt-pc.toml"), give_up);
    wait_mid_run(&run_dir, give_up);
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL).unwrap();
    let summary = finish(child, dir);
    assert_eq!(summary.outcome, RunOutcome::Failed, "{summary:?}");
    assert_eq!(summary.failed_process, Some(ProcessRole::Gateway), "{summary:?}");
    assert!(summary.error.as_deref().is_some_and(|e| e.contains("gateway")), "{summary:?}");
    assert_every_state_recorded(&summary);
    assert!(summary.leftover_files.is_empty(), "{summary:?}");
    let killed = summary
        .processes
        .iter()
        .find(|p| p.host.as_deref() == Some("rt-pc") && p.name == ProcessRole::Gateway);
    assert!(killed.is_some_and(|p| p.exit.contains("SIGKILL")), "{summary:?}");
}

#[test]
fn a_controller_killed_on_its_own_host_is_named_by_the_plants_host() {
    // 20 s: without its launcher's report the run would go on (the plant's watchdog applying
    // the safe tensions) to its end.
    let text = split_experiment("split_controller.toml", "split-remote", |doc| {
        doc["plant"].as_table_mut().unwrap().insert("duration_s".into(), 20.0.into());
    });
    let dir = std::env::temp_dir().join(unique_run_id("split-remote"));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("experiment.toml");
    std::fs::write(&file, &text).unwrap();
    let run_id = format!("split-remote-{}", std::process::id());
    // Each host's part by its own launcher, as on two machines.
    let host = |name: &str| {
        Command::new(binary("xneck"))
            .args(["run", "--json", file.to_str().unwrap(), "--results", dir.join(name).to_str().unwrap()])
            .args(["--host", name, "--run-id", &run_id, "--gateway", env!("CARGO_BIN_EXE_xneck-gateway")])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (robot, rt_pc) = (host("robot"), host("rt-pc"));
    let give_up = Instant::now() + Duration::from_secs(90);
    wait_mid_run(&dir.join("robot").join(&run_id), give_up);
    let controller = pid_of(&dir.join("rt-pc").join(&run_id).join("controller.toml"), give_up);
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(controller), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let summary_of = |mut child: Child, name: &str| -> RunSummary {
        wait_with_timeout(&mut child, Duration::from_secs(120), name);
        let mut out = String::new();
        std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{name}: {e}: {out}"))
    };
    let (robot, rt_pc) = (summary_of(robot, "robot's launcher"), summary_of(rt_pc, "rt-pc's launcher"));
    std::fs::remove_dir_all(&dir).unwrap();
    // The plant's host named the role and its cause, and stopped the run well before its end.
    assert_eq!(robot.outcome, RunOutcome::Failed, "{robot:?}");
    assert_eq!(robot.failed_process, Some(ProcessRole::Controller), "{robot:?}");
    assert!(
        robot.faults.iter().any(|f| f.role == ProcessRole::Controller && f.cause == FaultCause::Killed),
        "{robot:?}"
    );
    let ProcessReport::Plant(plant) = process(&robot, ProcessRole::Plant, "robot") else { panic!() };
    assert!(plant.states_published < 10_000, "stopped at the fault, not at 20 s: {robot:?}");
    assert_every_state_recorded(&robot);
    // The controller's host saw the signal; neither host left shared memory.
    assert_eq!(rt_pc.failed_process, Some(ProcessRole::Controller), "{rt_pc:?}");
    let killed = rt_pc.processes.iter().find(|p| p.name == ProcessRole::Controller);
    assert!(killed.is_some_and(|p| p.exit.contains("SIGKILL")), "{rt_pc:?}");
    assert!(robot.leftover_files.is_empty() && rt_pc.leftover_files.is_empty(), "{robot:?} {rt_pc:?}");
}

#[test]
fn a_watcher_on_a_third_host_sees_the_loop_and_ends_with_the_run() {
    let text = split_experiment("split_controller.toml", "split-watch", |doc| {
        doc["plant"].as_table_mut().unwrap().insert("duration_s".into(), 2.0.into());
    });
    let doc: toml::Table = text.parse().unwrap();
    let endpoint = doc["hosts"]["robot"]["listen"][0].as_str().unwrap().to_string();
    // Started before the run: it waits for the robot's gateway to listen.
    let mut watcher = Command::new(env!("CARGO_BIN_EXE_xneck-watch"))
        .args(["--connect", &endpoint, "--json", "--wait-s", "120", "--live", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Its live view's URL on stderr; a Foxglove client subscribes before the run starts.
    let stderr = std::io::BufReader::new(watcher.stderr.take().unwrap());
    let mut lines = stderr.lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| l.split_whitespace().find(|w| w.starts_with("ws://")).map(str::to_string))
        .expect("the watcher prints its live view's URL");
    let client = std::thread::spawn(move || {
        foxglove_client::watch(&url, Duration::from_secs(120)).map_err(|e| e.to_string())
    });
    let log = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>().join("\n"));
    // A second watcher waits for a run that never comes: it ends once the robot's gateway closed
    // its link and it stayed down.
    let mut unrequited = Command::new(env!("CARGO_BIN_EXE_xneck-watch"))
        .args(["--connect", &endpoint, "--run-id", "no-such-run", "--wait-s", "120", "--link-lost-s", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let (child, dir) = start(&text, "split-watch");
    let summary = finish(child, dir);
    let status = wait_or_kill(&mut watcher, Duration::from_secs(60));
    let unrequited_status = wait_or_kill(&mut unrequited, Duration::from_secs(30));
    let mut unrequited_log = String::new();
    std::io::Read::read_to_string(&mut unrequited.stderr.take().unwrap(), &mut unrequited_log).unwrap();
    assert!(
        unrequited_status.is_some_and(|s| !s.success()) && unrequited_log.contains("before any state came"),
        "{unrequited_status:?}: {unrequited_log}"
    );
    let mut out = String::new();
    std::io::Read::read_to_string(&mut watcher.stdout.take().unwrap(), &mut out).unwrap();
    let log = log.join().unwrap();
    let Some(status) = status else {
        panic!("xneck-watch did not end within 60 s; it printed\n{out}\nand logged\n{log}")
    };
    assert!(status.success(), "the watcher ends with the run's stop: {out}\n{log}");
    // Its live view closed each client's connection with a close frame before it exited.
    let channels = client.join().unwrap().unwrap_or_else(|e| panic!("{e}; the watcher logged\n{log}"));
    // The watcher costs the run nothing it could see: both hosts' gateways still end clean.
    check_split(&summary);
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(lines.len() >= 2, "one line per second of a 2 s run, and the last part: {out}");
    let run_id = summary.run_id.as_str();
    assert!(lines.iter().all(|l| l["run_id"] == run_id), "{out}");
    let total = |key: &str| lines.iter().map(|l| l[key].as_u64().unwrap()).sum::<u64>();
    let ProcessReport::Plant(plant) = process(&summary, ProcessRole::Plant, "robot") else { panic!() };
    let (states, unseen) = (total("states"), total("states_unseen"));
    // The first states may come before the watcher's link (it sees from its first state on).
    assert!(states > plant.states_published / 2 && states + unseen <= plant.states_published, "{out}");
    assert!(total("commands") > 0, "the controller's commands cross from rt-pc: {out}");
    let last = lines.last().unwrap();
    let final_alpha: Vec<f64> =
        last["alpha_deg"].as_array().unwrap().iter().map(|a| a.as_f64().unwrap()).collect();
    for (seen, recorded) in final_alpha.iter().zip(&plant.final_alpha_rad) {
        assert!((seen - recorded.to_degrees()).abs() < 0.05, "the last state seen is the run's end: {out}");
    }
    assert!(lines.iter().any(|l| l["round_trip_p50_us"].as_f64().is_some_and(|v| v > 0.0)), "{out}");
    assert!(lines.iter().any(|l| l["tracking_error_max_deg"].is_number()), "{out}");
    // The live view carried the loop within its schemas, at most at its rate cap (200 Hz) in
    // simulated time.
    for topic in ["/live/joint_state", "/live/tensions", "/live/output", "/live/round_trip_us"] {
        let channel = channels.values().find(|c| c.topic == topic).unwrap_or_else(|| panic!("no {topic}"));
        let validator = jsonschema::validator_for(&channel.schema).unwrap();
        assert!(
            channel.messages.iter().all(|(_, m)| validator.is_valid(m)),
            "{topic} against {}",
            channel.schema
        );
        let times: Vec<f64> =
            channel.messages.iter().map(|(_, m)| m["sim_time_s"].as_f64().unwrap()).collect();
        assert!(times.len() > 10 && times.len() <= 401, "{topic}: {} messages", times.len());
        assert!(
            times.windows(2).all(|w| w[1] > w[0]) && times.iter().all(|t| (0.0..=2.0).contains(t)),
            "{topic}"
        );
    }
}

#[test]
fn lockstep_with_the_udp_bridge_on_the_robot_and_the_controller_elsewhere_equals_the_in_process_run() {
    let free_udp = || std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let text = split_experiment("ctc_alpha2_udp.toml", "split-udp", |doc| {
        let (bridge_port, device_port) = (free_udp(), free_udp());
        let bridge = doc["bridge"].as_table_mut().unwrap();
        bridge.insert("port".into(), i64::from(bridge_port).into());
        bridge.insert("device_address".into(), format!("127.0.0.1:{device_port}").into());
        doc["plant"].as_table_mut().unwrap().insert("pacing".into(), "lockstep".into());
    });
    let offline = Experiment::from_toml(&text).unwrap().offline(&RoleParams::default()).unwrap();
    let (child, dir) = start(&text, "split-udp");
    let summary = finish(child, dir);
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary:?}");
    assert!(summary.record_complete && summary.leftover_files.is_empty(), "{summary:?}");
    let ProcessReport::Bridge(bridge) = process(&summary, ProcessRole::Plant, "robot") else {
        panic!("the plant role is the bridge: {summary:?}")
    };
    // The bridge's host watchdog runs on wall time (a device does not wait): a stall of the
    // machine past its limit sends safe tensions and the run leaves the in-process one.
    assert_eq!(bridge.fault, None, "the run was not stalled past the host watchdog: {bridge:?}");
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&bridge.final_alpha_rad),
        bits(&offline.final_alpha_rad),
        "split bridge run vs in-process"
    );
    assert!(
        matches!(process(&summary, ProcessRole::Device, "robot"), ProcessReport::FakeDevice(_)),
        "{summary:?}"
    );
}
