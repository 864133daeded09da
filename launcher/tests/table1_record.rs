//! A flexible-load run of the process set records Table I's figures, as `xneck shaper table1`
//! computes them in process.

use std::path::Path;

/// `xneck <args>`'s standard output as JSON (the command must succeed).
fn xneck_json(args: &[&str]) -> serde_json::Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_xneck")).args(args).output().unwrap();
    assert!(out.status.success(), "xneck {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("xneck {args:?}: {e}"))
}

/// A Table I case run by `xneck run` (lockstep) records the figures `xneck shaper table1` prints
/// for that case, computed by the same code from the recorded states and poses, and draws the tip
/// error and the tilt. The process run ends at the experiment's 8.5 s, `xneck shaper table1` 6 s
/// after the motion: the same states up to there, and the later ones do not raise the maximum.
/// The tip error is recomputed from the published tip and tool positions: 1e-9 mm allows for the
/// rounding of that difference (about 1e-13 mm).
#[test]
fn a_table1_case_run_records_the_figures_of_xneck_shaper_table1() {
    let table1 = xneck_json(&["shaper", "table1", "--json"]);
    for case in [1, 4] {
        let dir =
            Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("rec-table1-{case}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = format!("{}/../experiments/table1_case{case}.toml", env!("CARGO_MANIFEST_DIR"));
        let mut doc: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
        doc["name"] = format!("rec-table1-{case}-{}", std::process::id()).into();
        doc["plant"].as_table_mut().unwrap().insert("pacing".into(), "lockstep".into());
        let experiment = dir.join("experiment.toml");
        std::fs::write(&experiment, doc.to_string()).unwrap();
        // Case 1 prints summary.json; case 4 the lines for a person, which name the figures.
        let (experiment, results) = (experiment.to_str().unwrap(), dir.to_str().unwrap());
        let summary = if case == 1 {
            xneck_json(&["run", "--json", experiment, "--results", results])
        } else {
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_xneck"))
                .args(["run", experiment, "--results", results])
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
            for label in ["residual vibration", "peak deformation", "tilt"] {
                assert!(text.lines().any(|l| l.starts_with(label)), "no '{label}' line in\n{text}");
            }
            let run = std::fs::read_dir(&dir).unwrap().flatten().find(|e| e.path().is_dir()).unwrap();
            serde_json::from_slice(&std::fs::read(run.path().join("summary.json")).unwrap()).unwrap()
        };
        assert_eq!(summary["outcome"], "completed", "{summary:#}");
        let record = &summary["record"];
        let figures = &record["flexible"];
        let expected = &table1["cases"][case - 1];
        assert_eq!(expected["case"]["number"], case);
        for key in
            ["w_max_mm", "vibration_mm", "deformation_mm", "elastic_max_mm", "tilt_max_mrad", "motion_end_s"]
        {
            let (got, want) = (figures[key].as_f64().unwrap(), expected[key].as_f64().unwrap());
            assert!(
                (got - want).abs() <= 1e-9,
                "case {case} {key}: recorded {got}, xneck shaper table1 {want}"
            );
        }
        assert!(
            figures["vibration_mm"].as_f64().unwrap() > 0.0
                && figures["motion_end_s"].as_f64().unwrap() > 1.0
        );
        let run_dir = dir.join(summary["run_id"].as_str().unwrap());
        for png in ["tip_error.png", "tilt.png"] {
            assert!(
                record["files"].as_array().unwrap().contains(&png.into()),
                "case {case}: {png} not listed"
            );
            let size = std::fs::metadata(run_dir.join(png)).unwrap().len();
            assert!(size > 1000, "case {case}: {png} has {size} bytes");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
