//! `xneck run --live` end to end: a real Foxglove WebSocket client connects to a lockstep run
//! started with `--live-wait-client`, reads the advertisement, subscribes to every channel and
//! checks what arrives: JSON valid against each channel's advertised schema, sane values, no more
//! than the rate cap per simulated second, while the MCAP keeps the full rate; the checked-in
//! Foxglove layout plots fields of these channels. Also: a run nobody watches completes,
//! a bad rate or a taken port is refused naming it.

#[path = "support/foxglove_client.rs"]
mod foxglove_client;
#[path = "support/isolated.rs"]
mod isolated;

use isolated::Isolated;

use foxglove_client::{Received, watch};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use xneck_run::supervisor::{RunOutcome, RunSummary};

/// Guards against a hang (a run that never starts, a client that never gets a close), not a speed.
const HARD_TIMEOUT: Duration = Duration::from_secs(180);
const RATE_HZ: f64 = 100.0;
const CHANNELS: [&str; 5] =
    ["/live/joint_state", "/live/tensions", "/live/safe_mode", "/live/output", "/live/round_trip_us"];

fn results_dir(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("xneck-live-{tag}-{}", std::process::id()))
}

/// A 2 s lockstep run of the default arm, alpha2 controlled.
fn experiment(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("experiment.toml");
    let text = "name = \"live\"\n[plant]\npacing = \"lockstep\"\nduration_s = 2.0\nanswer_timeout_ms = 2000.0\n\
                [controller]\noutput = \"alpha2\"\n";
    std::fs::write(&path, text).unwrap();
    path
}

fn xneck_run(root: &Isolated, dir: &Path, live: &[&str]) -> Child {
    let experiment = experiment(dir);
    root.xneck()
        .args(["run", experiment.to_str().unwrap(), "--json", "--results", dir.to_str().unwrap()])
        .args(live)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Reads the launcher's stderr on a thread (so its pipe never fills); sends the live view's URL
/// when printed. Returns the whole stderr at the end.
fn watch_stderr(child: &mut Child) -> (mpsc::Receiver<String>, std::thread::JoinHandle<String>) {
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(stderr).lines() {
            let line = line.unwrap_or_default();
            if let Some(url) = line.split_whitespace().find(|w| w.starts_with("ws://")) {
                let _ = tx.send(url.to_string());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    (rx, reader)
}

/// Waits for the launcher's exit, killing it after [`HARD_TIMEOUT`].
fn wait(mut child: Child, started: Instant) -> Output {
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > HARD_TIMEOUT {
            child.kill().unwrap();
            panic!("the run did not end within {HARD_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn summary(output: &Output) -> RunSummary {
    let text = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn number(value: &Value, field: &str) -> f64 {
    value[field].as_f64().unwrap_or_else(|| panic!("{field} in {value}"))
}

#[test]
fn a_foxglove_client_sees_every_channel_of_a_lockstep_run_within_its_schema_and_rate() {
    let dir = results_dir("client");
    let root = Isolated::new();
    let started = Instant::now();
    let rate = RATE_HZ.to_string();
    let mut child =
        xneck_run(&root, &dir, &["--live", "127.0.0.1:0", "--live-rate-hz", &rate, "--live-wait-client"]);
    let (url, stderr) = watch_stderr(&mut child);
    let url = url.recv_timeout(HARD_TIMEOUT).expect("the launcher prints the live view's URL");
    let channels = watch(&url, HARD_TIMEOUT).unwrap();
    let output = wait(child, started);
    let stderr = stderr.join().unwrap();
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("open Foxglove → Open connection → Foxglove WebSocket"), "{stderr}");
    let s = summary(&output);
    assert_eq!(s.outcome, RunOutcome::Completed, "{stderr}");

    let topics: Vec<&str> = channels.values().map(|c| c.topic.as_str()).collect();
    assert_eq!(topics.len(), CHANNELS.len(), "{topics:?}");
    assert!(CHANNELS.iter().all(|t| topics.contains(t)), "{topics:?}");
    let period_ns = (1e9 / RATE_HZ).ceil() as u64;
    let mut by_topic = BTreeMap::new();
    for channel in channels.values() {
        let topic = &channel.topic;
        assert!(!channel.messages.is_empty(), "nothing on {topic}");
        let validator = jsonschema::validator_for(&channel.schema).unwrap();
        for (_, message) in &channel.messages {
            let errors: Vec<String> = validator.iter_errors(message).map(|e| e.to_string()).collect();
            assert!(errors.is_empty(), "{topic}: {message} against {}: {errors:?}", channel.schema);
        }
        // The log time is the simulated time, and the cap holds on it.
        for (log_time, message) in &channel.messages {
            assert_eq!(*log_time, (number(message, "sim_time_s") * 1e9).round() as u64, "{topic}: {message}");
        }
        for pair in channel.messages.windows(2) {
            assert!(pair[1].0 >= pair[0].0 + period_ns, "{topic}: {} then {}", pair[0].0, pair[1].0);
        }
        let cap = (2.0 * RATE_HZ) as usize + 1;
        assert!(channel.messages.len() <= cap, "{topic}: {} messages in 2 s", channel.messages.len());
        eprintln!("{topic}: {} messages", channel.messages.len());
        by_topic.insert(topic.as_str(), &channel.messages);
    }
    layout_plots_fields_of_the_channels(&channels);
    let record = s.record.as_ref().expect("a record");
    let full_rate = record.streams["joint_state"].samples;
    assert_eq!(full_rate, 2001, "the MCAP keeps every state");

    for (_, m) in by_topic["/live/joint_state"] {
        let alpha = m["alpha_deg"].as_array().unwrap();
        assert!(!alpha.is_empty() && alpha.len() == m["alpha_dot_deg_s"].as_array().unwrap().len(), "{m}");
        assert!(alpha.iter().all(|a| a.as_f64().unwrap().abs() < 360.0), "{m}");
    }
    for (_, m) in by_topic["/live/output"] {
        let (q, q_d) = (number(m, "q_deg"), number(m, "q_d_deg"));
        assert!(q.is_finite() && q_d.is_finite(), "{m}");
        assert!((number(m, "error_deg") - (q_d - q)).abs() < 1e-9, "{m}");
    }
    for (_, m) in by_topic["/live/tensions"] {
        assert!(number(m, "left_n") > 0.0 && number(m, "right_n") > 0.0, "{m}");
    }
    // Lockstep: no deadline, so neither misses nor safe mode.
    for (_, m) in by_topic["/live/safe_mode"] {
        assert_eq!((m["safe_mode"].as_bool(), m["deadline_misses"].as_u64()), (Some(false), Some(0)), "{m}");
    }
    // Lockstep: the plant measures no loop round trip; the controller's answers are stamped.
    for (_, m) in by_topic["/live/round_trip_us"] {
        assert!(m.get("loop_max_us").is_none(), "{m}");
        assert!(number(m, "answer_max_us") > 0.0, "{m}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Every path the checked-in Foxglove layout plots is a field of an advertised channel.
fn layout_plots_fields_of_the_channels(channels: &BTreeMap<u32, Received>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/foxglove/xneck-default-layout.json");
    let layout: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut plotted = 0;
    for panel in layout["configById"].as_object().unwrap().values() {
        for path in panel["paths"].as_array().unwrap() {
            let path = path["value"].as_str().unwrap();
            let (topic, field) = path.split_once('.').unwrap();
            let field = field.split('[').next().unwrap();
            let channel = channels.values().find(|c| c.topic == topic).unwrap_or_else(|| panic!("{path}"));
            assert!(channel.schema["properties"].get(field).is_some(), "{path}: not in {}", channel.schema);
            plotted += 1;
        }
    }
    assert!(plotted >= 10, "{layout}");
}

#[test]
fn a_run_nobody_watches_completes() {
    let dir = results_dir("alone");
    let root = Isolated::new();
    let started = Instant::now();
    let mut child = xneck_run(&root, &dir, &["--live=127.0.0.1:0"]);
    let (url, stderr) = watch_stderr(&mut child);
    let output = wait(child, started);
    let stderr = stderr.join().unwrap();
    assert!(url.try_recv().is_ok(), "{stderr}");
    assert!(output.status.success(), "{stderr}");
    let s = summary(&output);
    assert_eq!(s.outcome, RunOutcome::Completed, "{stderr}");
    assert_eq!(s.record.unwrap().streams["joint_state"].samples, 2001);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_bad_rate_or_a_taken_port_is_refused_naming_it() {
    let dir = results_dir("refused");
    let root = Isolated::new();
    for rate in ["0", "500", "NaN"] {
        let output = wait(xneck_run(&root, &dir, &["--live", "--live-rate-hz", rate]), Instant::now());
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success());
        assert!(stderr.contains("--live-rate-hz") && stderr.contains("at most 200"), "{stderr}");
    }
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let output = wait(xneck_run(&root, &dir, &["--live", &addr]), Instant::now());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains(&format!("starting the live view on {addr}")), "{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
}
