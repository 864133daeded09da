//! Every settings rule of the bridge and of the fake device names its field.

use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::device::FakeDeviceConfig;
use xneck_bridge::impair::Impairment;
use xneck_plant::config::{PlantConfig, PlantModel};

#[test]
fn defaults_are_valid_and_round_trip_through_toml() {
    let bridge = UdpPlantConfig::default();
    bridge.validate().unwrap();
    assert_eq!(toml::from_str::<UdpPlantConfig>(&toml::to_string(&bridge).unwrap()).unwrap(), bridge);
    let limited = UdpPlantConfig { slew_limit_n_per_s: Some(500.0), ..UdpPlantConfig::default() };
    assert_eq!(toml::from_str::<UdpPlantConfig>(&toml::to_string(&limited).unwrap()).unwrap(), limited);
    let device = FakeDeviceConfig::default();
    device.validate().unwrap();
    assert_eq!(toml::from_str::<FakeDeviceConfig>(&toml::to_string(&device).unwrap()).unwrap(), device);
}

#[test]
fn bridge_rules_name_their_field() {
    let d = UdpPlantConfig::default;
    let bad = [
        (UdpPlantConfig { joints: 0, ..d() }, "joints"),
        (UdpPlantConfig { joints: 9, ..d() }, "joints"),
        (UdpPlantConfig { bind_address: "localhost".into(), ..d() }, "bind_address"),
        (UdpPlantConfig { port: 0, ..d() }, "port"),
        (UdpPlantConfig { device_address: "127.0.0.1".into(), ..d() }, "device_address"),
        (UdpPlantConfig { device_address: "127.0.0.1:0".into(), ..d() }, "device_address"),
        (UdpPlantConfig { device_period_ms: 0.0, ..d() }, "device_period_ms"),
        (UdpPlantConfig { device_period_ms: f64::NAN, ..d() }, "device_period_ms"),
        (UdpPlantConfig { connect_timeout_ms: -1.0, ..d() }, "connect_timeout_ms"),
        (UdpPlantConfig { idle_timeout_ms: 0.0, ..d() }, "idle_timeout_ms"),
        (UdpPlantConfig { hello_interval_ms: f64::INFINITY, ..d() }, "hello_interval_ms"),
        (UdpPlantConfig { watchdog_periods: 0, ..d() }, "watchdog_periods"),
        (UdpPlantConfig { f_min_n: -1.0, ..d() }, "f_min_n"),
        (UdpPlantConfig { f_max_n: 0.0, ..d() }, "f_max_n"),
        (UdpPlantConfig { safe_tension_n: [5.0, 200.0], ..d() }, "safe_tension_n"),
        (UdpPlantConfig { f_min_n: 20.0, ..d() }, "safe_tension_n"),
        (UdpPlantConfig { slew_limit_n_per_s: Some(0.0), ..d() }, "slew_limit_n_per_s"),
    ];
    for (config, field) in bad {
        let e = config.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains(field), "{e}");
    }
    let e = toml::from_str::<UdpPlantConfig>("prot = 5").unwrap_err().to_string();
    assert!(e.contains("unknown field"), "{e}");
    let e = toml::from_str::<UdpPlantConfig>("out_of_range = \"wrap\"").unwrap_err().to_string();
    assert!(e.contains("unknown variant"), "{e}");
}

#[test]
fn fake_device_rules_name_their_field() {
    let d = FakeDeviceConfig::default;
    let p = PlantConfig::default;
    let lossy = |p| Impairment { loss_probability: p, ..Impairment::default() };
    let bad = [
        (FakeDeviceConfig { plant: PlantConfig { joints: 9, ..p() }, ..d() }, "joints"),
        (FakeDeviceConfig { plant: PlantConfig { rate_hz: 0.0, ..p() }, ..d() }, "rate_hz"),
        (FakeDeviceConfig { plant: PlantConfig { rate_hz: 3000.0, ..p() }, ..d() }, "step_s"),
        (FakeDeviceConfig { plant: PlantConfig { duration_s: 0.0, ..p() }, ..d() }, "duration_s"),
        (
            FakeDeviceConfig { plant: PlantConfig { initial_tension_n: [f64::NAN, 1.0], ..p() }, ..d() },
            "initial_tension_n",
        ),
        (FakeDeviceConfig { bind_address: "::x".into(), ..d() }, "bind_address"),
        (FakeDeviceConfig { port: 0, ..d() }, "port"),
        (FakeDeviceConfig { host_address: "nowhere".into(), ..d() }, "host_address"),
        (FakeDeviceConfig { host_timeout_ms: 0.0, ..d() }, "host_timeout_ms"),
        (FakeDeviceConfig { resend_timeout_ms: f64::NAN, ..d() }, "resend_timeout_ms"),
        (FakeDeviceConfig { plant: PlantConfig { watchdog_periods: 0, ..p() }, ..d() }, "watchdog_periods"),
        (
            FakeDeviceConfig { plant: PlantConfig { safe_tension_n: [-1.0, 1.0], ..p() }, ..d() },
            "safe_tension_n",
        ),
        (FakeDeviceConfig { plant: PlantConfig { model: PlantModel::FlexibleLoad, ..p() }, ..d() }, "model"),
        (
            FakeDeviceConfig { plant: PlantConfig { open_loop_tension_n: Some([10.0; 2]), ..p() }, ..d() },
            "open_loop_tension_n",
        ),
        (FakeDeviceConfig { impair_send: lossy(1.5), ..d() }, "impair_send"),
        (FakeDeviceConfig { impair_receive: lossy(-0.1), ..d() }, "impair_receive"),
        (
            FakeDeviceConfig { impair_send: Impairment { latency_ms: -1.0, ..Impairment::default() }, ..d() },
            "impair_send",
        ),
    ];
    for (config, field) in bad {
        let e = config.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
    }
    let e = FakeDeviceConfig { impair_receive: lossy(2.0), ..d() }.validate().unwrap_err().to_string();
    assert!(e.contains("loss_probability"), "{e}");
    let e =
        toml::from_str::<FakeDeviceConfig>("[impair_send]\nlos_probability = 0.1").unwrap_err().to_string();
    assert!(e.contains("unknown field"), "{e}");
}

/// Just above each upper bound the setting is refused naming its field and rule; the bound
/// itself is accepted.
#[test]
fn each_upper_bound_is_refused_just_above_it_and_accepted_at_it() {
    use xneck_bridge::config::{MAX_DEVICE_PERIOD_MS, MAX_TIMEOUT_MS};
    use xneck_bridge::impair::MAX_LATENCY_MS;
    use xneck_plant::config::MAX_WATCHDOG_S;
    let above = |bound: f64| bound * (1.0 + 1e-9);
    let b = UdpPlantConfig::default;
    // An hour of device periods at the default 1 ms period.
    let watchdog = (MAX_WATCHDOG_S * 1e3 / b().device_period_ms) as u32;
    let bridge = [
        (
            UdpPlantConfig { device_period_ms: above(MAX_DEVICE_PERIOD_MS), ..b() },
            UdpPlantConfig { device_period_ms: MAX_DEVICE_PERIOD_MS, watchdog_periods: 1, ..b() },
        ),
        (
            UdpPlantConfig { connect_timeout_ms: above(MAX_TIMEOUT_MS), ..b() },
            UdpPlantConfig { connect_timeout_ms: MAX_TIMEOUT_MS, ..b() },
        ),
        (
            UdpPlantConfig { idle_timeout_ms: above(MAX_TIMEOUT_MS), ..b() },
            UdpPlantConfig { idle_timeout_ms: MAX_TIMEOUT_MS, ..b() },
        ),
        (
            UdpPlantConfig { hello_interval_ms: above(MAX_TIMEOUT_MS), ..b() },
            UdpPlantConfig { hello_interval_ms: MAX_TIMEOUT_MS, ..b() },
        ),
        (
            UdpPlantConfig { watchdog_periods: watchdog + 1, ..b() },
            UdpPlantConfig { watchdog_periods: watchdog, ..b() },
        ),
        // The watchdog's bound is in time: a longer period allows fewer periods.
        (
            UdpPlantConfig { watchdog_periods: 3601, device_period_ms: 1000.0, ..b() },
            UdpPlantConfig { watchdog_periods: 3600, device_period_ms: 1000.0, ..b() },
        ),
    ];
    let rules = [
        ("device_period_ms", "must be within 0.01..=1000"),
        ("connect_timeout_ms", "must be within (0, 3600000] ms"),
        ("idle_timeout_ms", "must be within (0, 3600000] ms"),
        ("hello_interval_ms", "must be within (0, 3600000] ms"),
        ("watchdog_periods", "must be at most 3600 s (one hour) of device periods"),
        ("watchdog_periods", "must be at most 3600 s (one hour) of device periods"),
    ];
    for ((refused, accepted), (field, rule)) in bridge.into_iter().zip(rules) {
        let e = refused.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.rule.starts_with(rule), "{e}");
        assert_eq!(accepted.validate(), Ok(()), "{accepted:?}");
    }
    let d = FakeDeviceConfig::default;
    let late = |latency_ms| Impairment { latency_ms, ..Impairment::default() };
    let device = [
        (
            FakeDeviceConfig { host_timeout_ms: above(MAX_TIMEOUT_MS), ..d() },
            FakeDeviceConfig { host_timeout_ms: MAX_TIMEOUT_MS, ..d() },
        ),
        (
            FakeDeviceConfig { resend_timeout_ms: above(MAX_TIMEOUT_MS), ..d() },
            FakeDeviceConfig { resend_timeout_ms: MAX_TIMEOUT_MS, ..d() },
        ),
        (
            FakeDeviceConfig { impair_send: late(above(MAX_LATENCY_MS)), ..d() },
            FakeDeviceConfig { impair_send: late(MAX_LATENCY_MS), ..d() },
        ),
        (
            FakeDeviceConfig { impair_receive: late(above(MAX_LATENCY_MS)), ..d() },
            FakeDeviceConfig { impair_receive: late(MAX_LATENCY_MS), ..d() },
        ),
        // The device's watchdog is the plant's (an hour of periods at its rate).
        (
            FakeDeviceConfig {
                plant: PlantConfig {
                    watchdog_periods: (MAX_WATCHDOG_S * d().plant.rate_hz) as u32 + 1,
                    ..d().plant
                },
                ..d()
            },
            FakeDeviceConfig {
                plant: PlantConfig {
                    watchdog_periods: (MAX_WATCHDOG_S * d().plant.rate_hz) as u32,
                    ..d().plant
                },
                ..d()
            },
        ),
    ];
    let rules = [
        ("host_timeout_ms", "must be within (0, 3600000] ms"),
        ("resend_timeout_ms", "must be within (0, 3600000] ms"),
        ("impair_send", "must be within 0..=1000"),
        ("impair_receive", "must be within 0..=1000"),
        ("watchdog_periods", "must be at most 3600 s (one hour) of periods"),
    ];
    for ((refused, accepted), (field, rule)) in device.into_iter().zip(rules) {
        let e = refused.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.rule.starts_with(rule), "{e}");
        assert_eq!(accepted.validate(), Ok(()), "{accepted:?}");
    }
}
