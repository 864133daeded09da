//! Every timing setting of the plant has an upper bound: just above it the setting is refused
//! with its field and rule, never accepted (a huge time-out would panic converting to a
//! `Duration`; a huge duration would overflow the launcher's time limit).

use xneck_plant::config::{MAX_ANSWER_TIMEOUT_MS, MAX_DURATION_S, MAX_RATE_HZ, MAX_WATCHDOG_S, PlantConfig};

fn error_of(config: PlantConfig) -> String {
    config.validate().unwrap_err().to_string()
}

#[test]
fn each_timing_bound_is_refused_just_above_it_with_its_field_and_rule() {
    let d = PlantConfig::default;
    let above = |bound: f64| bound * (1.0 + 1e-9);
    let cases = [
        (PlantConfig { rate_hz: above(MAX_RATE_HZ), ..d() }, "`rate_hz`: must be within 1..=10000"),
        // At most one step per period: 1/rate_hz is the longest step.
        (PlantConfig { step_s: above(1.0 / d().rate_hz), ..d() }, "`step_s`: the control period"),
        (PlantConfig { duration_s: above(MAX_DURATION_S), ..d() }, "`duration_s`: must be at most 86400"),
        (
            PlantConfig { answer_timeout_ms: above(MAX_ANSWER_TIMEOUT_MS), ..d() },
            "`answer_timeout_ms`: must be at most 60000",
        ),
        (PlantConfig { answer_timeout_ms: 1e30, ..d() }, "`answer_timeout_ms`: must be at most 60000"),
        (PlantConfig { answer_timeout_ms: f64::INFINITY, ..d() }, "`answer_timeout_ms`: must be finite"),
        (
            PlantConfig { watchdog_periods: (MAX_WATCHDOG_S * d().rate_hz) as u32 + 1, ..d() },
            "`watchdog_periods`: must be at most 3600 s",
        ),
    ];
    for (config, expected) in cases {
        let e = error_of(config);
        assert!(e.contains(expected), "expected {expected:?} in {e:?}");
    }
}

#[test]
fn each_timing_bound_itself_is_accepted() {
    let d = PlantConfig::default;
    let at_bounds = [
        PlantConfig { rate_hz: MAX_RATE_HZ, ..d() },
        PlantConfig { step_s: 1.0 / d().rate_hz, ..d() },
        PlantConfig { duration_s: MAX_DURATION_S, ..d() },
        PlantConfig { answer_timeout_ms: MAX_ANSWER_TIMEOUT_MS, ..d() },
        PlantConfig { watchdog_periods: (MAX_WATCHDOG_S * d().rate_hz) as u32, ..d() },
    ];
    for config in at_bounds {
        assert_eq!(config.validate(), Ok(()), "{config:?}");
    }
}
