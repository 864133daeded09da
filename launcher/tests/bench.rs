//! `xneck bench transport` end to end, for a fraction of a second: with no layout option it runs
//! in the default experiment's real-time layout and says so per row, the report has every variant
//! asked for, with non-empty, well-formed histograms, and no shared-memory file of the benchmark
//! remains; the latency benchmark's real runs, driven through the library. No timing is asserted
//! (the machine is shared and noisy).

use serde_json::Value;
use std::process::{Command, Stdio};

#[test]
fn short_transport_bench_runs_in_the_default_experiments_layout_reports_every_variant_and_cleans_up() {
    let results = std::env::temp_dir().join(format!("xneck-bench-test-{}", std::process::id()));
    let child = Command::new(env!("CARGO_BIN_EXE_xneck"))
        .args([
            "bench",
            "transport",
            "--duration",
            "0.2",
            "--warmup",
            "0.05",
            "--rates",
            "2000",
            "--transports",
            "iceoryx2/waiter-flag,udp",
            "--results",
            results.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let dirs: Vec<_> = std::fs::read_dir(&results).unwrap().flatten().map(|e| e.path()).collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    let dir = &dirs[0];
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("bench.json")).unwrap()).unwrap();
    assert_eq!(report["kind"], "transport");
    assert!(report["machine"]["cores"].as_u64().unwrap() >= 1);
    assert!(report["machine"]["command"].as_str().unwrap().contains("bench transport"));
    // No layout option: the default experiment's plant settings for the pinging side, its
    // controller's for the answering side, asked for by every row; each side got them, or the
    // report says what was refused (without privilege).
    let default =
        xneck_run::experiment::Experiment::from_toml(xneck_run::experiment::DEFAULT_EXPERIMENT).unwrap();
    let (ping, echo) = (default.plant.realtime, default.controller_realtime);
    assert_eq!(report["layout"]["kind"], "default-experiment", "{}", report["layout"]);
    assert_eq!(report["layout"]["ping"], serde_json::to_value(ping).unwrap());
    assert_eq!(report["layout"]["echo"], serde_json::to_value(echo).unwrap());
    let realtime = report["realtime"].as_str().unwrap();
    assert!(realtime.starts_with("Real-time layout — default experiment: ping side "), "{realtime}");
    let got = |side: &Value, asked: &xneck_runtime::realtime::RealtimeOptions| {
        let refused = !side["warnings"].as_array().unwrap().is_empty();
        let granted = side["fifo_priority"].as_u64() == asked.fifo_priority.map(u64::from)
            && side["cpu"].as_u64() == asked.cpu.map(|c| c as u64)
            && side["memory_locked"] == asked.lock_memory;
        assert!(granted || refused, "asked {asked:?}, got {side}");
    };
    let variants = report["transport"].as_array().unwrap();
    for v in variants {
        assert_eq!(v["layout"]["name"], "default experiment", "{}", v["layout"]);
        assert_eq!(v["layout"]["ping"], serde_json::to_value(ping).unwrap());
        assert_eq!(v["layout"]["echo"], serde_json::to_value(echo).unwrap());
        got(&v["ping_realtime"], &ping);
        got(&v["echo"]["realtime"], &echo);
    }
    let markdown = std::fs::read_to_string(dir.join("bench.md")).unwrap();
    assert!(markdown.contains("| ping side got | echo side got |"), "{markdown}");
    let row = |transport: &str| {
        markdown.lines().filter(|l| l.starts_with(&format!("| {transport} | 2000 Hz | "))).count()
    };
    let layout_rows = markdown.lines().filter(|l| l.contains(" | default experiment | ")).count();
    assert_eq!((row("udp"), layout_rows), (2, 4), "a row per variant, one per layout table row: {markdown}");
    // Two transports × (back to back, 2 kHz).
    assert_eq!(variants.len(), 4, "{variants:?}");
    for transport in ["iceoryx2/waiter-flag", "udp"] {
        for mode in ["back-to-back", "periodic"] {
            let v = variants
                .iter()
                .find(|v| v["transport"] == transport && v["mode"] == mode)
                .unwrap_or_else(|| panic!("no {transport} {mode} in {variants:?}"));
            assert!(v["skipped"].is_null());
            assert!(v["exchanges"].as_u64().unwrap() > 0, "{v}");
            assert_eq!(v["coordinated_omission_corrected"], mode == "periodic");
            for histogram in ["round_trip", "forward", "back"] {
                let q = &v[histogram]["percentiles"];
                let at = |k: &str| q[k].as_f64().unwrap_or_else(|| panic!("{histogram}.{k} in {v}"));
                assert!(q["samples"].as_u64().unwrap() > 0);
                assert!(at("p50_us") > 0.0);
                assert!(at("p50_us") <= at("p90_us") && at("p90_us") <= at("p99_us"));
                assert!(at("p99_us") <= at("p999_us") && at("p999_us") <= at("p9999_us"));
                assert!(at("p9999_us") <= at("max_us"));
                assert!(!v[histogram]["ccdf"].as_array().unwrap().is_empty());
            }
            assert_eq!(v["leftover_files"].as_array().unwrap().len(), 0, "{v}");
        }
    }
    assert!(dir.join("bench.md").exists() && dir.join("transport_ccdf.png").exists());
    // The benchmark's iceoryx2 files carry its run ids, bench-<pid>-<n>.
    let run_prefix =
        xneck_runtime::ipc::file_prefix(&xneck_runtime::services::RunServices::new("r").unwrap());
    let prefix = format!("{}bench-{pid}-", run_prefix.strip_suffix("r_").unwrap());
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    std::fs::remove_dir_all(&results).unwrap();
}

#[test]
fn the_latency_plan_runs_the_process_set_once_per_load_rate_and_strategy() {
    use xneck_bench::latency::{LatencyPlan, run_process_set};
    use xneck_bench::layout::BenchLayout;
    use xneck_bench::load::{Load, default_hog_cpu};
    use xneck_run::supervisor::RunOutcome;
    use xneck_runtime::ipc::{StopFlag, WaitStrategy};

    let results = std::env::temp_dir().join(format!("xneck-bench-latency-test-{}", std::process::id()));
    let plan = LatencyPlan {
        loads: vec![Load::Quiet, Load::Hog],
        rounds: 1,
        hog_cpu: default_hog_cpu(None),
        rates: vec![500.0],
        strategies: vec![WaitStrategy::Event, WaitStrategy::BusyPoll],
        duration_s: 0.2,
        layout: BenchLayout::normal(),
        runs_dir: results.clone(),
        executable: env!("CARGO_BIN_EXE_xneck").into(),
    };
    let mut seen = Vec::new();
    let runs = run_process_set(&plan, &StopFlag::never(), |v| seen.push((v.load, v.strategy))).unwrap();
    let (event, busy) = (WaitStrategy::Event, WaitStrategy::BusyPoll);
    assert_eq!(seen, [(Load::Quiet, event), (Load::Quiet, busy), (Load::Hog, event), (Load::Hog, busy)]);
    assert_eq!(runs.len(), 4);
    for v in &runs {
        assert_eq!(v.outcome, RunOutcome::Completed, "{v:?}");
        assert_eq!((v.rate_hz, v.duration_s), (500.0, 0.2));
        // 0.2 s at 500 Hz: states 0..=100.
        assert_eq!(v.states_published, Some(101), "{v:?}");
        assert!(v.record_complete && v.leftover_files == 0, "{v:?}");
        assert!(v.round_trip.is_some() && v.period_jitter.is_some(), "{v:?}");
        assert_eq!(v.jitter_series.len(), 100, "one interval per pair of states");
        assert!(v.processes.iter().all(|p| p.realtime.is_some()), "{v:?}");
        assert_eq!(v.layout, Some(BenchLayout::normal()));
        assert!(v.run_dir.starts_with(&results));
    }
    let stopped = StopFlag::never();
    stopped.set();
    assert!(run_process_set(&plan, &stopped, |_| {}).unwrap().is_empty(), "a set stop runs nothing");
    std::fs::remove_dir_all(&results).unwrap();
}
