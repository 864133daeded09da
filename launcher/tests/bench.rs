//! `xneck bench transport` end to end, for a fraction of a second: the report has every variant
//! asked for, with non-empty, well-formed histograms, and no shared-memory file of the benchmark
//! remains. No timing is asserted (the machine is shared and noisy).

use serde_json::Value;
use std::process::{Command, Stdio};

#[test]
fn short_transport_bench_reports_every_variant_and_cleans_up() {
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
    let variants = report["transport"].as_array().unwrap();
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
    let prefix = format!("xneck_bench-{pid}-");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    std::fs::remove_dir_all(&results).unwrap();
}
