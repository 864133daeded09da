//! Bad controller settings give an error naming the field and the rule, never a panic.

use xneck_common::{ArmParams, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig, ControllerError, MAX_RATE_HZ};

fn build<const N: usize>(config: &ControllerConfig) -> Result<ComputedTorque<N>, ControllerError> {
    ComputedTorque::new(TendonArm::new(ArmParams::default()).unwrap(), config)
}

fn output(text: &str) -> xneck_common::Output {
    text.parse().unwrap()
}

fn field_of(error: &ControllerError) -> &'static str {
    match error {
        ControllerError::InvalidSetting { field, .. } => field,
        ControllerError::Output(_) => "output",
        other => panic!("unexpected error kind: {other}"),
    }
}

#[test]
fn defaults_are_valid_and_round_trip_through_toml() {
    let config = ControllerConfig::default();
    config.validate().unwrap();
    assert_eq!(ControllerConfig::from_toml(&config.to_toml()).unwrap(), config);
    assert_eq!(ControllerConfig::from_toml("").unwrap(), config);
    build::<2>(&config).unwrap();
}

#[test]
fn bad_settings_name_their_field() {
    let base = ControllerConfig::default();
    let cases = [
        (ControllerConfig { f_min_n: 60.0, ..base.clone() }, "f_max_n", "must be > f_min_n"),
        (ControllerConfig { f_max_n: 10.0, ..base.clone() }, "f_max_n", "must be > f_min_n"),
        (ControllerConfig { kp_per_s2: -1.0, ..base.clone() }, "kp_per_s2", "must be >= 0"),
        (ControllerConfig { kd_per_s: -0.1, ..base.clone() }, "kd_per_s", "must be >= 0"),
        (ControllerConfig { ki_per_s3: -5.0, ..base.clone() }, "ki_per_s3", "must be >= 0"),
        (ControllerConfig { f_min_n: -1.0, ..base.clone() }, "f_min_n", "must be >= 0"),
        (ControllerConfig { kp_per_s2: f64::NAN, ..base.clone() }, "kp_per_s2", "must be finite"),
        (ControllerConfig { f_max_n: f64::INFINITY, ..base.clone() }, "f_max_n", "must be finite"),
        (ControllerConfig { rate_hz: 0.0, ..base.clone() }, "rate_hz", "must be > 0"),
        (
            ControllerConfig { rate_hz: MAX_RATE_HZ * (1.0 + 1e-9), ..base.clone() },
            "rate_hz",
            "must be at most 100000",
        ),
        (ControllerConfig { rate_hz: 1e300, ..base.clone() }, "rate_hz", "must be at most 100000"),
        (ControllerConfig { ki_per_s3: f64::INFINITY, ..base.clone() }, "ki_per_s3", "must be finite"),
        (
            ControllerConfig { output: output("row:1,0,0"), ..base.clone() },
            "output",
            "row length must equal joints",
        ),
        (
            ControllerConfig { output: output("row:0,0"), ..base.clone() },
            "output",
            "row must not be all zeros",
        ),
        (
            ControllerConfig { output: output("row:1,inf"), ..base.clone() },
            "output",
            "row entries must be finite",
        ),
        (
            ControllerConfig { output: output("alpha3"), ..base.clone() },
            "output",
            "joint index must be 1..=joints",
        ),
    ];
    for (config, field, rule) in cases {
        let error = build::<2>(&config).expect_err(&format!("accepted {config:?}"));
        assert_eq!(field_of(&error), field, "{error}");
        let message = error.to_string();
        assert!(message.contains(field) && message.contains(rule), "message: {message}");
    }
}

#[test]
fn the_largest_rate_is_accepted() {
    let config = ControllerConfig { rate_hz: MAX_RATE_HZ, ..ControllerConfig::default() };
    assert_eq!(config.validate(), Ok(()));
    build::<2>(&config).unwrap();
}

#[test]
fn toml_rejects_unknown_keys_and_checks_rules() {
    let unknown = ControllerConfig::from_toml("kp = 3.0").unwrap_err();
    assert!(matches!(unknown, ControllerError::Config(ref m) if m.contains("unknown field")), "{unknown}");
    // An output that names no row is refused as the file is read.
    let unknown = ControllerConfig::from_toml("output = \"beta\"").unwrap_err().to_string();
    assert!(unknown.contains("`output`") && unknown.contains("expected alpha<i>, gamma"), "{unknown}");
    let inverted = ControllerConfig::from_toml("f_min_n = 30.0\nf_max_n = 20.0").unwrap_err();
    assert_eq!(field_of(&inverted), "f_max_n");
    let parsed = ControllerConfig::from_toml("output = \"alpha2\"\nkp_per_s2 = 100.0").unwrap();
    assert_eq!(parsed.kp_per_s2, 100.0);
    assert_eq!(parsed.row::<2>().unwrap(), xneck_common::JointVector::<2>::new(0.0, 1.0));
}
