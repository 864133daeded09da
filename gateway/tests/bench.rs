//! `xneck bench transport`'s Zenoh rows: the gateway path (two `xneck-gateway` processes between
//! two iceoryx2 domains) and Zenoh peer to peer (`xneck-zenoh-bench`) measure every ping, lose
//! none, and leave no shared memory; the gateways forward every ping and answer and refuse none.

use std::process::{Command, Stdio};
use std::time::Duration;
use xneck_bench::report::BenchReport;
use xneck_pingpong::transport::Transport;
use xneck_tests::{binary, unique_run_id, wait_with_timeout};

#[test]
fn zenoh_rows_measure_every_ping_and_leave_nothing_behind() {
    // The bench finds the Zenoh executables beside itself: this test's target directory.
    for exe in ["xneck-gateway", "xneck-zenoh-bench"] {
        assert!(binary("xneck").with_file_name(exe).is_file(), "{exe} is not beside xneck");
    }
    let dir = std::env::temp_dir().join(unique_run_id("bench-zenoh"));
    let mut child = Command::new(binary("xneck"))
        .args(["bench", "transport", "--transports", "zenoh/gateway,zenoh/peer,udp"])
        .args(["--duration", "0.5", "--warmup", "0.2", "--rates", "200", "--no-back-to-back"])
        .args(["--sizes", "0,1024", "--results", dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let status = wait_with_timeout(&mut child, Duration::from_secs(120), "xneck bench transport");
    assert!(status.success(), "{status}");
    let run = std::fs::read_dir(&dir).unwrap().next().unwrap().unwrap().path();
    let report: BenchReport =
        serde_json::from_str(&std::fs::read_to_string(run.join("bench.json")).unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();

    assert_eq!(report.transport.len(), 6, "{report:#?}");
    for v in &report.transport {
        let what = format!("{} at {} B", v.transport.name(), v.payload_size);
        if v.transport == Transport::Gateway && v.payload_size != 0 {
            assert!(v.skipped.as_deref().is_some_and(|r| r.contains("own message types")), "{what}: {v:?}");
            continue;
        }
        assert_eq!(v.skipped, None, "{what}");
        // 0.5 s at 200 Hz: 100 measured pings, each answered.
        assert_eq!((v.exchanges, v.lost), (100, 0), "{what}: {v:?}");
        assert!(v.round_trip.is_some() && v.echo.echoed >= 100, "{what}: {v:?}");
        assert!(v.leftover_files.is_empty(), "{what}: {:?}", v.leftover_files);
        if v.transport == Transport::Gateway {
            assert_eq!(v.gateways.len(), 2, "{what}");
            for gateway in &v.gateways {
                for stream in &gateway.streams {
                    assert!(stream.forwarded >= 100, "{what}: {stream:?}");
                    assert_eq!(
                        (stream.refused.total(), stream.dropped.total()),
                        (0, 0),
                        "{what}: {stream:?}"
                    );
                }
            }
        }
    }
}
