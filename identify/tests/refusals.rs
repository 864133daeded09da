//! Each refusal, triggered by a record made for it; the message names the cause.

mod support;

use std::path::Path;
use xneck_common::ArmParams;
use xneck_identify::{FitOptions, IdentifyError, Record, identify};
use xneck_plant::excitation::{ExcitationConfig, ExcitationStep, MultisineConfig};

fn options() -> FitOptions {
    FitOptions { tension_noise_draws: 4, ..FitOptions::default() }
}

fn refusal(record: &Record, options: &FitOptions) -> IdentifyError {
    match identify(record, &ArmParams::default(), options) {
        Ok(fit) => panic!("expected a refusal, got a fit: {:?}", fit.parameters),
        Err(e) => e,
    }
}

fn steps(list: &[([f64; 2], f64)]) -> ExcitationConfig {
    ExcitationConfig {
        steps: list.iter().map(|&(tension_n, hold_s)| ExcitationStep { tension_n, hold_s }).collect(),
        multisine: None,
    }
}

#[test]
fn a_constant_tension_excites_no_mass() {
    let record = support::record::<2>(&ArmParams::default(), &steps(&[([20.0, 10.0], 1.0)]), 1);
    let e = refusal(&record, &options());
    let text = e.to_string();
    assert!(matches!(e, IdentifyError::NotIdentifiable { .. }), "{text}");
    assert!(text.contains("not identifiable from this record"), "{text}");
}

#[test]
fn a_record_without_rest_is_refused() {
    let multisine = MultisineConfig { duration_s: 1.0, ..MultisineConfig::default() };
    let excitation = ExcitationConfig { steps: vec![], multisine: Some(multisine) };
    let record = support::record::<2>(&ArmParams::default(), &excitation, 2);
    let e = refusal(&record, &options());
    assert!(matches!(e, IdentifyError::NoRest { .. }), "{e}");
    assert!(e.to_string().contains("no rest segment"), "{e}");
}

#[test]
fn another_arms_joint_count_is_refused() {
    let record = support::record::<3>(&ArmParams::default(), &steps(&[([20.0, 10.0], 0.2)]), 3);
    let e = refusal(&record, &FitOptions { joints: Some(2), ..options() });
    assert!(matches!(e, IdentifyError::JointCount { expected: 2, found: 3 }), "{e}");
    assert!(e.to_string().contains("3 joints"), "{e}");
}

#[test]
fn a_short_record_is_refused() {
    let mut record = support::record::<2>(&ArmParams::default(), &steps(&[([20.0, 10.0], 0.2)]), 4);
    record.time_s.truncate(20);
    record.alpha_rad.truncate(40);
    record.tension_n.truncate(20);
    let e = refusal(&record, &options());
    assert!(matches!(e, IdentifyError::TooShort { .. }) && e.to_string().contains("20 samples"), "{e}");
}

#[test]
fn pure_noise_is_not_explained() {
    // The tensions of a real excitation, angles that have nothing to do with them: a seeded
    // random count held for 0.3 s at a time (rests, so the fit gets to try).
    let mut record = support::record::<2>(
        &ArmParams::default(),
        &steps(&[([10.0, 10.0], 0.3), ([40.0, 10.0], 0.6), ([10.0, 40.0], 0.6), ([30.0, 30.0], 0.6)]),
        5,
    );
    let q = std::f64::consts::TAU / 4096.0;
    for k in 0..record.len() {
        for j in 0..2 {
            let block = (k / 300) as u64 * 2 + j as u64;
            let counts = (block.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 58) as f64 - 32.0;
            record.alpha_rad[k * 2 + j] = counts * 7.0 * q;
        }
    }
    let e = refusal(&record, &FitOptions { counts_per_rev: Some(4096), ..options() });
    assert!(matches!(e, IdentifyError::Unexplained { .. }), "{e}");
    assert!(e.to_string().contains("does not explain the record"), "{e}");
}

#[test]
fn a_missing_column_names_column_and_file() {
    let dir = std::env::temp_dir().join(format!("xneck-identify-missing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("joint_state.csv");
    std::fs::write(&file, "seq,sim_time_s,alpha_rad_1,alpha_rad_2,tension_n_l\n0,0,0,0,10\n").unwrap();
    let e = Record::from_path(&dir).unwrap_err();
    let text = e.to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(matches!(e, IdentifyError::MissingColumn { .. }), "{text}");
    assert!(text.contains("tension_n_r") && text.contains("joint_state.csv"), "{text}");
    let e = Record::from_path(Path::new("/nonexistent/record.csv")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/record.csv"), "{e}");
}

#[test]
fn small_rests_do_not_tell_the_springs_stiffness_from_their_free_length() {
    // Rests within about 15° of the middle: the springs stay in their linear range, where only
    // k·(l − l0) shows.
    let gentle = steps(&[([10.0, 10.0], 0.5), ([16.0, 12.0], 1.0), ([12.0, 16.0], 1.0), ([15.0, 15.0], 1.0)]);
    let record = support::record::<2>(&ArmParams::default(), &gentle, 6);
    let free =
        xneck_identify::FreeParam::parse_list("spring_stiffness_n_per_m,spring_free_length_m").unwrap();
    let e = refusal(&record, &FitOptions { free, ..options() });
    let text = e.to_string();
    assert!(matches!(e, IdentifyError::Indistinguishable { .. }), "{text}");
    assert!(text.contains("cannot be told apart") && text.contains("fix one"), "{text}");
}
