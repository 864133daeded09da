//! `xneck run` in lockstep — plant, controller and shaper as separate processes over iceoryx2 —
//! reproduces the in-process run of the same experiment bit for bit, for the default
//! experiment (α₂, jerk-limited reference: stable), for α₁ (non-minimum phase: not stable) and
//! for the open-loop tension step (the plant alone), for the default experiment with the
//! plant swapped for the fake device behind the UDP bridge, and for the four flexible-load
//! cases of Table I (shaper in tool-pose mode and the flexible plant), for α₁ by stable
//! inversion (n = 2 and 3), and for the identification excitation the controller role plays to
//! a stand-in lab arm (simulated, and behind the UDP bridge).

use std::process::{Command, Stdio};
use std::time::Duration;
use xneck_run::experiment::{DEFAULT_EXPERIMENT, Experiment, FlexibleOutcome};
use xneck_run::params::RoleParams;
use xneck_run::supervisor::{ProcessReport, RunOutcome, RunSummary};
use xneck_runtime::messages::ProcessRole;
use xneck_tests::{binary, unique_run_id, wait_with_timeout};

/// `text` with the plant in lockstep, named after the test (the launcher's run id adds its pid).
fn lockstep(text: &str, tag: &str) -> String {
    let mut doc: toml::Table = text.parse().unwrap();
    doc["name"] = toml::Value::String(format!("t-{tag}"));
    doc["plant"].as_table_mut().unwrap().insert("pacing".into(), "lockstep".into());
    doc.to_string()
}

/// Runs `experiment` through `xneck run`; returns the summary.
fn process_set(experiment: &str, tag: &str) -> RunSummary {
    let dir = std::env::temp_dir().join(unique_run_id(tag));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("experiment.toml");
    std::fs::write(&file, experiment).unwrap();
    let mut child = Command::new(binary("xneck"))
        .args(["run", "--json", file.to_str().unwrap(), "--results", dir.to_str().unwrap()])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_with_timeout(&mut child, Duration::from_secs(180), "xneck run");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    let summary: RunSummary = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    assert!(status.success(), "{summary:?}");
    std::fs::remove_dir_all(dir).unwrap();
    summary
}

/// The plant's report of a run that completed, recorded every state and left no file behind.
fn plant_report(summary: &RunSummary) -> &ProcessReport {
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary:?}");
    assert!(summary.record_complete, "{summary:?}");
    assert!(summary.leftover_files.is_empty(), "{summary:?}");
    let plant = summary.processes.iter().find(|p| p.name == ProcessRole::Plant).unwrap();
    plant.report.as_ref().unwrap_or_else(|| panic!("the plant printed no report: {summary:?}"))
}

/// The final joint angles of an arm plant: the simulator's or the bridge's.
fn final_alpha_rad(report: &ProcessReport) -> &[f64] {
    match report {
        ProcessReport::Plant(r) => &r.final_alpha_rad,
        ProcessReport::Bridge(r) => &r.final_alpha_rad,
        other => panic!("not an arm plant's report: {other:?}"),
    }
}

fn bits(values: impl IntoIterator<Item = f64>) -> Vec<u64> {
    values.into_iter().map(f64::to_bits).collect()
}

/// The process-set run equals the in-process run (within `ulps` units in the last place: 0 is bit
/// for bit); returns the in-process outcome.
fn check(text: &str, tag: &str, ulps: u64) -> xneck_run::experiment::OfflineRun {
    let text = lockstep(text, tag);
    let offline = Experiment::from_toml(&text).unwrap().offline(&RoleParams::default()).unwrap();
    let summary = process_set(&text, tag);
    let got = bits(final_alpha_rad(plant_report(&summary)).iter().copied());
    let expected = bits(offline.final_alpha_rad.iter().copied());
    let apart = got.iter().zip(&expected).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(apart <= ulps, "process set differs from in-process by {apart} ulp: {got:?} vs {expected:?}");
    if let Some(controller) = summary.processes.iter().find(|p| p.name == ProcessRole::Controller) {
        let Some(ProcessReport::Controller(report)) = &controller.report else {
            panic!("no controller report: {controller:?}")
        };
        assert_eq!(report.reference_misses, 0);
    }
    offline
}

#[test]
fn default_experiment_in_lockstep_equals_the_in_process_run() {
    let outcome = check(DEFAULT_EXPERIMENT, "default", 0).closed_loop.unwrap();
    assert!(outcome.stable && !outcome.saturated, "{outcome:?}");
}

#[test]
fn alpha1_experiment_in_lockstep_equals_the_in_process_run() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments/ctc_alpha1.toml"))
            .unwrap();
    let outcome = check(&text, "alpha1", 0).closed_loop.unwrap();
    assert!(!outcome.stable, "alpha1 is not minimum phase: {outcome:?}");
}

#[test]
fn open_loop_experiment_in_lockstep_equals_the_in_process_step() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments/open_loop.toml"))
        .unwrap();
    // Bit for bit since serde_json parses floats exactly (`float_roundtrip`): the 1-ulp
    // difference seen before was the launcher re-reading the plant's JSON report.
    let outcome = check(&text, "open-loop", 0);
    // Fig. 2: the step [10, 10] → [20, 10] N settles at [14.0°, 12.4°].
    for (got, want) in outcome.final_alpha_rad.iter().zip([14.0, 12.4]) {
        assert!((got.to_degrees() - want).abs() < 0.05, "{} vs {want}", got.to_degrees());
    }
}

/// A UDP port free right now (the system picks it, then releases it for the process to bind).
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn default_experiment_through_the_udp_bridge_equals_the_in_process_run() {
    let (bridge_port, device_port) = (free_port(), free_port());
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments/ctc_alpha2_udp.toml"))
            .unwrap();
    let mut doc: toml::Table = text.parse().unwrap();
    let bridge = doc["bridge"].as_table_mut().unwrap();
    bridge.insert("port".into(), i64::from(bridge_port).into());
    bridge.insert("device_address".into(), format!("127.0.0.1:{device_port}").into());
    // f64 crosses the protocol unchanged: the same bits as the simulated plant in process.
    let outcome = check(&doc.to_string(), "udp", 0).closed_loop.unwrap();
    assert!(outcome.stable, "{outcome:?}");
}

/// Table I case `n` as a lockstep process set (shaper in tool-pose mode, flexible plant): its
/// final state equals the in-process twin's bit for bit; returns the twin's outcome.
fn table1_case(n: u8) -> FlexibleOutcome {
    let path = format!("{}/../experiments/table1_case{n}.toml", env!("CARGO_MANIFEST_DIR"));
    let tag = format!("table1-case{n}");
    let text = lockstep(&std::fs::read_to_string(path).unwrap(), &tag);
    let experiment = Experiment::from_toml(&text).unwrap();
    let offline = experiment.offline(&RoleParams::default()).unwrap().flexible.unwrap();
    let summary = process_set(&text, &tag);
    let ProcessReport::FlexiblePlant(plant) = plant_report(&summary) else {
        panic!("not the flexible plant's report: {summary:?}")
    };
    assert_eq!(plant.states_published, experiment.plant.ticks() + 1, "{plant:?}");
    assert_eq!(plant.commands_applied, experiment.plant.ticks(), "{plant:?}");
    assert_eq!(plant.deadline_misses, 0);
    assert_eq!(plant.late_answers, 0);
    assert_eq!(summary.record.as_ref().unwrap().streams["tool_pose"].missing, 0, "{summary:?}");
    assert_eq!(plant.final_time_s.to_bits(), offline.final_time_s.to_bits());
    assert_eq!(bits(plant.final_tool_position_m), bits(offline.final_tool_position_m), "case {n}");
    assert_eq!(bits(plant.final_tilt_rad), bits(offline.final_tilt_rad), "case {n}");
    assert_eq!(bits(plant.final_tip_m), bits(offline.final_tip_m), "case {n}");
    assert_eq!(bits(plant.final_deflection_m), bits(offline.final_deflection_m), "case {n}");
    offline
}

#[test]
fn table1_cases_in_lockstep_equal_the_in_process_runs_and_keep_the_order_of_table_1() {
    let [c1, c2, c3, c4] = [1, 2, 3, 4].map(|n| table1_case(n).figures);
    // Case 1 is the paper's 12.3 mm reference; the FIR removes the residual vibration, the
    // compensation the deformation during the move.
    assert!((10.0..14.0).contains(&c1.w_max_mm), "{c1:?}");
    assert!(c3.vibration_mm < 0.05 * c1.vibration_mm, "{c3:?} vs {c1:?}");
    assert!(c4.deformation_mm < c3.deformation_mm, "{c4:?} vs {c3:?}");
    assert!(c4.deformation_mm < 0.2 * c1.deformation_mm, "{c4:?} vs {c1:?}");
    assert!(c2.deformation_mm < c1.deformation_mm, "{c2:?} vs {c1:?}");
}

/// α1 by stable inversion (the shaper's preview filter, the controller's stand-in row and outer
/// integral): the lockstep process set equals the in-process run bit for bit, for n = 2 and 3.
#[test]
fn alpha1_inversion_in_lockstep_equals_the_in_process_run() {
    for (file, tag) in [("alpha1_inversion.toml", "inversion"), ("alpha1_inversion_n3.toml", "inversion-n3")]
    {
        let path = format!("{}/../experiments/{file}", env!("CARGO_MANIFEST_DIR"));
        let outcome = check(&std::fs::read_to_string(path).unwrap(), tag, 0).closed_loop.unwrap();
        assert!(outcome.stable && !outcome.saturated, "{file}: {outcome:?}");
    }
}

/// `experiments/identify_excitation_lockstep.toml` with its world's parameter file named by an
/// absolute path (the test runs it from a directory of its own), and that world's sets.
fn excitation_experiment() -> (toml::Table, RoleParams) {
    let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments"));
    let text = std::fs::read_to_string(dir.join("identify_excitation_lockstep.toml")).unwrap();
    let params = Experiment::from_toml(&text).unwrap().role_params(dir).unwrap().sets();
    assert_ne!(params.plant, params.model, "the excitation's world is not the default arm");
    let mut doc: toml::Table = text.parse().unwrap();
    let world = dir.join(doc["plant"]["params"].as_str().unwrap());
    doc["plant"].as_table_mut().unwrap().insert("params".into(), world.to_str().unwrap().into());
    (doc, params)
}

/// The process set's final angles equal the in-process run's bit for bit, on `params`.
fn check_played(text: &str, tag: &str, params: &RoleParams) {
    let text = lockstep(text, tag);
    let offline = Experiment::from_toml(&text).unwrap().offline(params).unwrap();
    let summary = process_set(&text, tag);
    // The bridge reports what the device's encoders read; the fake device its arm's true angles.
    let report = match summary.processes.iter().find_map(|p| match &p.report {
        Some(ProcessReport::FakeDevice(device)) => Some(&device.final_alpha_rad),
        _ => None,
    }) {
        Some(device) => device.as_slice(),
        None => final_alpha_rad(plant_report(&summary)),
    };
    assert!(summary.record_complete, "{summary:?}");
    assert_eq!(bits(report.iter().copied()), bits(offline.final_alpha_rad.iter().copied()), "{summary:?}");
    let controller = summary.processes.iter().find(|p| p.name == ProcessRole::Controller).unwrap();
    let Some(ProcessReport::Controller(report)) = &controller.report else { panic!("{controller:?}") };
    assert_eq!(report.commands_sent, 10_001, "the player answers every state: {report:?}");
}

#[test]
fn identification_excitation_in_lockstep_equals_the_in_process_run() {
    let (doc, params) = excitation_experiment();
    check_played(&doc.to_string(), "excite", &params);
}

#[test]
fn identification_excitation_through_the_udp_bridge_equals_the_in_process_run() {
    let (mut doc, params) = excitation_experiment();
    let (bridge_port, device_port) = (free_port(), free_port());
    doc["plant"].as_table_mut().unwrap().insert("kind".into(), "udp".into());
    let bridge: toml::Table = toml::from_str(&format!(
        "bind_address = \"127.0.0.1\"\nport = {bridge_port}\ndevice_address = \"127.0.0.1:{device_port}\""
    ))
    .unwrap();
    doc.insert("bridge".into(), bridge.into());
    doc.insert("fake_device".into(), toml::Table::new().into());
    check_played(&doc.to_string(), "excite-udp", &params);
}

/// The default experiment through the bridge on a Dynamixel bus (`xneck-fake-dynamixel` on a
/// pty, byte pacing at 4 Mbps, Fast Sync Read), lockstep, through `xneck run`: it equals, to
/// 1e-12 rad, the in-process run through the bus's quantization (`xneck run --offline`: encoder
/// counts, the velocity estimate, current units), with every state recorded and answered, the
/// fake bus's report and each bus device's counts in the summary.
#[test]
fn default_experiment_through_a_dynamixel_bus_equals_the_quantized_in_process_run() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../experiments/ctc_alpha2_dynamixel_lockstep.toml"
    ))
    .unwrap();
    let mut doc: toml::Table = text.parse().unwrap();
    let link = std::env::temp_dir().join(unique_run_id("dxl-link"));
    doc["dynamixel"].as_table_mut().unwrap().insert("port".into(), link.to_str().unwrap().into());
    let text = lockstep(&doc.to_string(), "dynamixel");
    let experiment = Experiment::from_toml(&text).unwrap();
    let offline = experiment.offline(&RoleParams::default()).unwrap();
    let summary = process_set(&text, "dynamixel");
    let ProcessReport::Bridge(bridge) = plant_report(&summary) else { panic!("{summary:?}") };
    assert_eq!(bridge.states_published, experiment.plant.ticks() + 1, "{summary:?}");
    let fake = summary.processes.iter().find_map(|p| match &p.report {
        Some(ProcessReport::FakeDynamixel(fake)) => Some(fake),
        _ => None,
    });
    let fake = fake.unwrap_or_else(|| panic!("no fake bus report: {summary:?}"));
    assert!(fake.final_state_answered, "{fake:?}");
    assert_eq!((fake.ticks, fake.crc_errors, fake.sync_reads), (experiment.plant.ticks(), 0, 0), "{fake:?}");
    for (got, want) in fake.final_alpha_rad.iter().zip(&offline.final_alpha_rad) {
        assert!((got - want).abs() <= 1e-12, "{got} vs the quantized in-process {want}");
    }
    let ids: Vec<u8> = bridge.servos.iter().map(|s| s.id).collect();
    assert_eq!(ids, [1, 2, 11, 12], "every device of the bus named in the summary: {summary:?}");
    assert!(!link.exists(), "the fake bus removed its link");
}
