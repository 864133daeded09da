//! `xneck identify arm`: a record CSV in, the fitted parameter file out, which `xneck params
//! --params` reads back and every command that takes a parameter file accepts.

#[path = "support/isolated.rs"]
mod isolated;

use isolated::Isolated;
use xneck_common::ArmParams;
use xneck_identify::synthetic;
use xneck_plant::excitation::{ExcitationConfig, ExcitationStep};
use xneck_plant::sensors::{SensorConfig, Sensors};

#[test]
fn identify_arm_writes_a_parameter_file_that_params_reads() {
    let isolated = Isolated::new();
    let dir = isolated.root().join("record");
    std::fs::create_dir_all(&dir).unwrap();
    let truth = ArmParams {
        pulley_radius_m: 1.05 * ArmParams::default().pulley_radius_m,
        spring_stiffness_n_per_m: 570.0,
        ..ArmParams::default()
    };
    let step = |tension_n, hold_s| ExcitationStep { tension_n, hold_s };
    let excitation = ExcitationConfig {
        steps: vec![
            step([10.0, 10.0], 0.5),
            step([40.0, 10.0], 1.0),
            step([10.0, 40.0], 1.0),
            step([30.0, 20.0], 0.5),
        ],
        multisine: None,
    };
    let mut sensors = Sensors::new(&SensorConfig {
        encoder_counts_per_rev: 4096,
        tension_noise_n: 0.1,
        seed: 3,
        ..SensorConfig::default()
    })
    .unwrap();
    let record = synthetic::record::<2>(&truth, &excitation.sequence(), &mut sensors, 1000.0).unwrap();
    let csv = dir.join("excitation.csv");
    std::fs::write(&csv, record.to_csv()).unwrap();

    let out = isolated
        .xneck()
        .args(["identify", "arm"])
        .arg(&csv)
        .args(["--free", "pulley_radius_m,spring_stiffness_n_per_m", "--counts-per-rev", "4096"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let fitted = dir.join("fitted_params.toml");
    for text in ["pulley_radius_m", "95 % interval", "correlation", "residual RMS", "4096 counts/rev"] {
        assert!(stdout.contains(text), "{text} missing from:\n{stdout}");
    }
    assert!(stdout.contains(&fitted.display().to_string()), "where the file went:\n{stdout}");

    let params = isolated.xneck().arg("params").arg("--params").arg(&fitted).output().unwrap();
    assert!(params.status.success(), "{}", String::from_utf8_lossy(&params.stderr));
    let back = ArmParams::from_toml(&String::from_utf8_lossy(&params.stdout)).unwrap();
    assert_eq!(back, ArmParams::from_toml(&std::fs::read_to_string(&fitted).unwrap()).unwrap());
    assert!((back.pulley_radius_m / truth.pulley_radius_m - 1.0).abs() < 0.01, "{back:?}");
    assert!((back.spring_stiffness_n_per_m / truth.spring_stiffness_n_per_m - 1.0).abs() < 0.01, "{back:?}");

    // Every command that takes a parameter file takes the fitted one, as the plant's and as the
    // model's.
    let f = fitted.to_str().unwrap();
    let out = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let (open_loop, ctc, inversion, runs) = (out("open-loop"), out("ctc"), out("inversion"), out("runs"));
    let commands: [&[&str]; 7] = [
        &["equilibrium", "--params", f, "--tension", "20,10"],
        &["zeros", "--params", f, "--tension", "20,10", "--output", "alpha2"],
        &["stability", "--params", f],
        &["simulate", "open-loop", "--params", f, "--out", &open_loop],
        &["simulate", "ctc", "--params", f, "--model-params", f, "--out", &ctc],
        &["simulate", "inversion", "--params", f, "--model-params", f, "--out", &inversion],
        &["run", "--offline", "--plant-params", f, "--model-params", f, "--results", &runs],
    ];
    for args in commands {
        let taken = isolated.xneck().args(args).output().unwrap();
        assert!(
            taken.status.success(),
            "xneck {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&taken.stderr)
        );
    }

    // --json, started from the fitted file (--params), reports a fit that stays there; a missing
    // column is named.
    let json = isolated
        .xneck()
        .args(["identify", "arm"])
        .arg(&csv)
        .arg("--params")
        .arg(&fitted)
        .args(["--free", "pulley_radius_m", "--json", "--out"])
        .arg(dir.join("again.toml"))
        .output()
        .unwrap();
    assert!(json.status.success(), "{}", String::from_utf8_lossy(&json.stderr));
    let value: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(value["parameters"][0]["name"], "pulley_radius_m");
    assert!(value["out"].as_str().unwrap().ends_with("again.toml"));
    let change = value["parameters"][0]["relative_change"].as_f64().unwrap();
    assert!(change.abs() < 1e-3, "{change}");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "time_s,alpha_rad_1,tension_n_l\n0,0,10\n").unwrap();
    let refused = isolated.xneck().args(["identify", "arm"]).arg(&bad).output().unwrap();
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("tension_n_r") && stderr.contains("bad.csv"), "{stderr}");
}
