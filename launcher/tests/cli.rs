//! The `xneck` binary end to end: JSON outputs carry the paper's figures, bad input fails with a
//! message that names the problem.

use serde_json::Value;
use std::process::{Command, Output};

fn xneck(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xneck")).args(args).output().expect("xneck runs")
}

fn json(args: &[&str]) -> Value {
    let out = xneck(args);
    assert!(out.status.success(), "xneck {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("valid JSON")
}

fn stderr_of_failure(args: &[&str]) -> String {
    let out = xneck(args);
    assert!(!out.status.success(), "xneck {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn equilibrium_reproduces_fig2() {
    let v = json(&["equilibrium", "--joints", "2", "--tension", "20,10", "--json"]);
    let alpha: Vec<f64> = v["alpha_deg"].as_array().unwrap().iter().map(|a| a.as_f64().unwrap()).collect();
    assert!((alpha[0] - 14.0).abs() < 1e-4 && (alpha[1] - 12.4).abs() < 1e-4, "{alpha:?}");
    assert!(v["residual_nm"].as_f64().unwrap() < 1e-10);
}

#[test]
fn zeros_give_the_minimum_phase_verdicts() {
    for (output, expected) in [("alpha1", false), ("alpha2", true), ("gamma", true)] {
        let v = json(&["zeros", "--joints", "2", "--tension", "20,10", "--output", output, "--json"]);
        assert_eq!(v["minimum_phase"], expected, "{output}: {v}");
        assert_eq!(v["zeros_left"].as_array().unwrap().len(), 2);
        assert_eq!(v["poles"].as_array().unwrap().len(), 4);
    }
}

#[test]
fn stability_table_has_one_row_per_output() {
    let v = json(&["stability", "--joints", "2..4", "--sweep", "20", "--json"]);
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 3 + 4 + 5);
    for row in rows {
        let (n, output) = (row["joints"].as_u64().unwrap(), row["output"].as_str().unwrap());
        let expected = output == format!("alpha{n}") || output == "gamma";
        assert_eq!(row["minimum_phase"], expected, "{row}");
        assert_eq!(row["points"], 20);
    }
}

#[test]
fn open_loop_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("xneck-cli-open-loop-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let v = json(&["simulate", "open-loop", "--duration", "0.5", "--out", out, "--json"]);
    assert_eq!(v["alpha1_starts_opposite"], true);
    for file in ["trajectory.csv", "plot.png", "summary.json"] {
        assert!(dir.join(file).metadata().unwrap().len() > 0, "{file} missing");
    }
    let csv = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    assert!(csv.starts_with("time_s,alpha1_rad,alpha2_rad,alpha1_dot_rad_s,alpha2_dot_rad_s"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_input_is_named() {
    let params = std::env::temp_dir().join(format!("xneck-bad-params-{}.toml", std::process::id()));
    std::fs::write(&params, "diagonal_length_m = 0.04\n").unwrap();
    let e = stderr_of_failure(&["equilibrium", "--tension", "20,10", "--params", params.to_str().unwrap()]);
    assert!(e.contains("diagonal_length_m") && e.contains("L > b"), "{e}");
    std::fs::remove_file(params).unwrap();
    assert!(stderr_of_failure(&["equilibrium", "--joints", "9", "--tension", "20,10"]).contains("1 to 8"));
    assert!(stderr_of_failure(&["equilibrium", "--joints", "0", "--tension", "20,10"]).contains("1 to 8"));
    assert!(stderr_of_failure(&["equilibrium", "--tension", "20,-1"]).contains(">= 0"));
    assert!(
        stderr_of_failure(&["zeros", "--tension", "20,10", "--output", "alpha3"]).contains("joint index")
    );
    assert!(stderr_of_failure(&["stability", "--joints", "2..9"]).contains("<= 8"));
}

#[test]
fn ctc_writes_its_outputs_and_verdicts() {
    let dir = std::env::temp_dir().join(format!("xneck-cli-ctc-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let v = json(&[
        "simulate",
        "ctc",
        "--joints",
        "2",
        "--output",
        "all",
        "--duration",
        "2.5",
        "--out",
        out,
        "--json",
    ]);
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for row in rows {
        for key in ["rms_error_deg", "max_error_deg", "min_tension_n", "max_tension_n"] {
            assert!(row[key].is_f64(), "{key} missing: {row}");
        }
        assert_eq!(row["final_alpha_deg"].as_array().unwrap().len(), 2);
        assert_eq!(row["stable"], row["zeros_minimum_phase"], "{row}");
        assert_eq!(row["stable"], row["output"] != "alpha1", "{row}");
        assert_eq!(row["saturated"], row["output"] == "alpha1", "{row}");
        let output = row["output"].as_str().unwrap();
        for file in ["trajectory.csv", "plot.png", "summary.json"] {
            assert!(dir.join(output).join(file).metadata().unwrap().len() > 0, "{output}/{file} missing");
        }
    }
    let csv = std::fs::read_to_string(dir.join("gamma/trajectory.csv")).unwrap();
    assert!(csv.starts_with(
        "time_s,alpha1_rad,alpha2_rad,alpha1_dot_rad_s,alpha2_dot_rad_s,q_rad,q_d_rad,f_left_n,f_right_n,saturated"
    ));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_controllers_model_is_model_params_and_controller_params_is_its_other_name() {
    let dir = std::env::temp_dir().join(format!("xneck-cli-model-{}", std::process::id()));
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/params/inversion-model-error.toml");
    for (command, figure) in [("ctc", "/rms_error_deg"), ("inversion", "/inversion/rms_error_deg")] {
        let out = dir.join(command);
        let run = |extra: &[&str]| {
            let base = ["simulate", command, "--duration", "2", "--out", out.to_str().unwrap(), "--json"];
            json(&[&base[..], extra].concat())
        };
        let own = run(&[]);
        let by_new_name = run(&["--model-params", model]);
        let by_old_name = run(&["--controller-params", model]);
        assert_eq!(own["controller_model_differs"], false, "{command}");
        assert_eq!(by_new_name["controller_model_differs"], true, "{command}");
        assert_eq!(by_new_name, by_old_name, "{command}: the two names are one option");
        assert_ne!(by_new_name.pointer(figure), own.pointer(figure), "{command}: the model was used");
        assert!(own.pointer(figure).is_some_and(Value::is_f64), "{command}: {own}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn ctc_bad_settings_are_named() {
    let config = std::env::temp_dir().join(format!("xneck-bad-ctc-{}.toml", std::process::id()));
    std::fs::write(&config, "f_min_n = 30.0\nf_max_n = 20.0\n").unwrap();
    let e = stderr_of_failure(&["simulate", "ctc", "--controller", config.to_str().unwrap()]);
    assert!(e.contains("f_max_n") && e.contains("must be > f_min_n"), "{e}");
    std::fs::write(&config, "kd_per_s = -1.0\n").unwrap();
    let e = stderr_of_failure(&["simulate", "ctc", "--controller", config.to_str().unwrap()]);
    assert!(e.contains("kd_per_s") && e.contains(">= 0"), "{e}");
    std::fs::remove_file(config).unwrap();
    let e = stderr_of_failure(&["simulate", "ctc", "--output", "row:1,0,0"]);
    assert!(e.contains("row length must equal joints"), "{e}");
    let e = stderr_of_failure(&["simulate", "ctc", "--output", "row:0,0"]);
    assert!(e.contains("all zeros"), "{e}");
    let e = stderr_of_failure(&["simulate", "ctc", "--duration", "1.5"]);
    assert!(e.contains("duration_s") && e.contains("stability window"), "{e}");
}

#[test]
fn the_identified_mode_feeds_table1_and_compare() {
    let dir = std::env::temp_dir().join(format!("xneck-cli-mode-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (csv, mode) = (dir.join("case1.csv"), dir.join("mode.toml"));
    let (csv, mode) = (csv.to_str().unwrap(), mode.to_str().unwrap());
    json(&["shaper", "table1", "--record-csv", csv, "--noise-pct", "1", "--json"]);
    let fit = json(&["shaper", "identify", csv, "--write", mode, "--json"]);
    let freq = fit["modes"][0]["freq_hz"].as_f64().unwrap();
    assert!((freq / 2.2 - 1.0).abs() < 0.01, "{fit}");
    assert!(fit["explained_variance"].as_f64().unwrap() > 0.99, "{fit}");
    let table1 = json(&["shaper", "table1", "--mode-from", mode, "--json"]);
    assert_eq!(table1["experiment"]["estimate"]["freq_hz"].as_f64(), Some(freq));
    assert_eq!(table1["identified"]["freq_hz"].as_f64(), Some(freq));
    let compare = json(&["shaper", "compare", "--mode-from", mode, "--json"]);
    assert_eq!(compare["setup"]["estimate"]["freq_hz"].as_f64(), Some(freq));
    std::fs::write(dir.join("mode.toml"), "[mode]\nfreq_hz = -1.0\n").unwrap();
    let e = stderr_of_failure(&["shaper", "compare", "--mode-from", mode]);
    assert!(e.contains("mode.toml: [mode]") && e.contains("freq_hz must be > 0 (got -1)"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn compare_tables_five_planners_and_plots_them() {
    let dir = std::env::temp_dir().join(format!("xneck-cli-compare-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("compare.png");
    let v = json(&["shaper", "compare", "--json", "--plot", png.to_str().unwrap()]);
    let runs = v["runs"].as_array().unwrap();
    let names: Vec<&str> = runs.iter().map(|r| r["planner"].as_str().unwrap()).collect();
    assert_eq!(names, ["acceleration-limited", "fir", "ruckig", "ruckig-zv", "ruckig-zvd"]);
    let figure = |i: usize, key: &str| runs[i][key].as_f64().unwrap();
    assert!((figure(0, "duration_s") - (0.6 / 0.8 + 0.8 / 2.0)).abs() < 1e-12);
    assert!(figure(1, "residual") < figure(0, "residual") / 100.0, "{v}");
    assert!(png.metadata().unwrap().len() > 0);
    std::fs::remove_dir_all(dir).unwrap();
    let e = stderr_of_failure(&["shaper", "compare", "--max-velocity-m-s", "-1"]);
    assert!(e.contains("max_velocity_m_s must be > 0 (got -1)"), "{e}");
}
