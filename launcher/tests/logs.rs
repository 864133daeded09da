//! The structured logs of a run: every process of a lockstep run, and the launcher, writes JSON
//! lines labelled with the run and its role to `results/<run-id>/logs/<role>.jsonl`, with the
//! events of its life; `RUST_LOG` filters them.

#[path = "support/isolated.rs"]
mod isolated;

use isolated::Isolated;
use std::path::{Path, PathBuf};

/// Runs a short lockstep experiment under `results` with `RUST_LOG` set to `filter` (unset
/// without one) and returns the run's log directory.
fn run(results: &Path, filter: Option<&str>) -> PathBuf {
    std::fs::create_dir_all(results).unwrap();
    let experiment = results.join("experiment.toml");
    std::fs::write(
        &experiment,
        "name = \"logs\"\n[plant]\npacing = \"lockstep\"\nduration_s = 0.2\n[controller]\noutput = \"alpha2\"\n",
    )
    .unwrap();
    let root = Isolated::new();
    let mut command = root.xneck();
    command.args(["run", experiment.to_str().unwrap(), "--results", results.to_str().unwrap()]);
    command.env_remove("RUST_LOG");
    if let Some(filter) = filter {
        command.env("RUST_LOG", filter);
    }
    let out = command.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = std::fs::read_dir(results)
        .unwrap()
        .flatten()
        .find(|e| e.path().is_dir())
        .unwrap_or_else(|| panic!("no run directory in {}", results.display()));
    run.path().join("logs")
}

/// The lines of `<role>.jsonl`, each parsed, each checked to carry the run id and the role.
fn lines(logs: &Path, role: &str) -> Vec<serde_json::Value> {
    let path = logs.join(format!("{role}.jsonl"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let run_id = logs.parent().unwrap().file_name().unwrap().to_str().unwrap();
    text.lines()
        .map(|line| {
            let value: serde_json::Value =
                serde_json::from_str(line).unwrap_or_else(|e| panic!("{role}: {e}: {line}"));
            assert_eq!(value["span"]["run_id"], run_id, "{role}: {line}");
            assert_eq!(value["span"]["role"], role, "{role}: {line}");
            value
        })
        .collect()
}

fn messages(lines: &[serde_json::Value]) -> Vec<&str> {
    lines.iter().filter_map(|l| l["fields"]["message"].as_str()).collect()
}

#[test]
fn every_process_and_the_launcher_log_their_life_as_json_lines() {
    let results = std::env::temp_dir().join(format!("xneck-logs-info-{}", std::process::id()));
    let logs = run(&results, None);
    for role in ["plant", "controller", "shaper"] {
        let lines = lines(&logs, role);
        let messages = messages(&lines);
        for event in ["config loaded", "ports connected", "ready", "start", "stop", "exit"] {
            assert!(messages.contains(&event), "{role}: no '{event}' in {messages:?}");
        }
    }
    let launcher = lines(&logs, "launcher");
    let messages = messages(&launcher);
    for event in ["ready", "start", "stop"] {
        assert!(messages.contains(&event), "launcher: no '{event}' in {messages:?}");
    }
    std::fs::remove_dir_all(&results).unwrap();
}

#[test]
fn rust_log_filters_the_lines() {
    let results = std::env::temp_dir().join(format!("xneck-logs-warn-{}", std::process::id()));
    let logs = run(&results, Some("warn"));
    for role in ["plant", "controller", "shaper", "launcher"] {
        for line in lines(&logs, role) {
            let level = line["level"].as_str().unwrap();
            assert!(level == "WARN" || level == "ERROR", "{role}: {line}");
        }
    }
    std::fs::remove_dir_all(&results).unwrap();
}
