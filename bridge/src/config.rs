//! Settings of the UDP bridge ([`UdpPlantConfig`], the experiment's `[bridge]` with
//! `[plant] kind = "udp"`) and the bus-independent part the bridge loop runs on
//! ([`BridgeSettings`]).

use serde::{Deserialize, Serialize};
use std::net::{IpAddr, SocketAddr};
use std::time::Duration;
use xneck_runtime::ipc::WaitStrategy;
use xneck_runtime::realtime::RealtimeOptions;

/// A setting that breaks its rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid setting `{field}`: {rule} (got {value})")]
pub struct ConfigError {
    /// Field name in the settings file.
    pub field: &'static str,
    /// The rule.
    pub rule: &'static str,
    /// Offending value, as written.
    pub value: String,
}

pub(crate) fn broken(field: &'static str, rule: &'static str, value: impl ToString) -> ConfigError {
    ConfigError { field, rule, value: value.to_string() }
}

/// The plant's rules (tension limits, the fake device's arm and pacing) keep their field.
impl From<PlantConfigError> for ConfigError {
    fn from(e: PlantConfigError) -> Self {
        broken(e.field, e.rule, e.value)
    }
}

use xneck_plant::config::{MAX_WATCHDOG_S, PlantConfigError};
pub use xneck_plant::guard::RangePolicy;
use xneck_plant::guard::TensionLimits;

/// Settings of the bridge to a device speaking the UDP protocol of [`crate::protocol`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UdpPlantConfig {
    /// Joint count the device must report (1..=8). Default 2.
    pub joints: usize,
    /// Local IP address to bind. Default `127.0.0.1` (loopback: a device on the network needs
    /// the address of the interface it is wired to).
    pub bind_address: String,
    /// Local UDP port (1..=65535). Default 47000.
    pub port: u16,
    /// The device, `ip:port`; datagrams from anywhere else are dropped. Default `127.0.0.1:47001`.
    pub device_address: String,
    /// The device's control period (ms): the unit of the watchdog and the slew limit.
    /// Default 1; 0.01..=1000.
    pub device_period_ms: f64,
    /// Longest wait for a controller and then for the first state (ms). Default 10000;
    /// (0, 3600000].
    pub connect_timeout_ms: f64,
    /// After the first state, this long without a datagram from the device ends the run (ms).
    /// Default 1000; (0, 3600000].
    pub idle_timeout_ms: f64,
    /// Interval of the hellos sent until the first state arrives (ms). Default 100;
    /// (0, 3600000].
    pub hello_interval_ms: f64,
    /// Device periods a state may stay unanswered before the bridge sends `safe_tension_n`
    /// itself (host watchdog, ≥ 1, at most an hour of device periods). Default 50.
    pub watchdog_periods: u32,
    /// Tensions the host watchdog sends (N), within [f_min_n, f_max_n]. Default [10, 10].
    pub safe_tension_n: [f64; 2],
    /// Smallest tension the drives may be sent (N), ≥ 0. Default 0.
    pub f_min_n: f64,
    /// Largest tension the drives may be sent (N), > f_min_n. Default 100.
    pub f_max_n: f64,
    /// Tensions outside the range: clamp or reject. Default clamp.
    pub out_of_range: RangePolicy,
    /// Largest tension change per second (N/s), > 0; applied per device period. Default none.
    pub slew_limit_n_per_s: Option<f64>,
    /// How the bridge waits for commands. Default auto.
    pub wait: WaitStrategy,
    /// CPU pinning, locked memory, SCHED_FIFO (each optional, with fallback). Default none.
    pub realtime: RealtimeOptions,
}

impl Default for UdpPlantConfig {
    fn default() -> Self {
        Self {
            joints: 2,
            bind_address: "127.0.0.1".into(),
            port: 47000,
            device_address: "127.0.0.1:47001".into(),
            device_period_ms: 1.0,
            connect_timeout_ms: 10_000.0,
            idle_timeout_ms: 1000.0,
            hello_interval_ms: 100.0,
            watchdog_periods: 50,
            safe_tension_n: [10.0, 10.0],
            f_min_n: 0.0,
            f_max_n: 100.0,
            out_of_range: RangePolicy::Clamp,
            slew_limit_n_per_s: None,
            wait: WaitStrategy::default(),
            realtime: RealtimeOptions::default(),
        }
    }
}

/// Longest time-out or interval of the bridge and the fake device (ms): one hour.
pub const MAX_TIMEOUT_MS: f64 = 3_600_000.0;
/// Longest `device_period_ms` (ms).
pub const MAX_DEVICE_PERIOD_MS: f64 = 1000.0;

/// `value` within 0 < value ≤ [`MAX_TIMEOUT_MS`] and finite (every time-out).
pub(crate) fn check_ms(field: &'static str, value: f64) -> Result<(), ConfigError> {
    if value > 0.0 && value <= MAX_TIMEOUT_MS {
        Ok(())
    } else {
        Err(broken(field, "must be within (0, 3600000] ms", value))
    }
}

impl UdpPlantConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.bind_ip()?;
        if self.port == 0 {
            return Err(broken("port", "must be 1..=65535 (the device sends to it)", self.port));
        }
        self.device_socket()?;
        self.settings().map(|_| ())
    }

    fn bind_ip(&self) -> Result<IpAddr, ConfigError> {
        self.bind_address
            .parse()
            .map_err(|_| broken("bind_address", "must be an IP address", &self.bind_address))
    }

    fn device_socket(&self) -> Result<SocketAddr, ConfigError> {
        match self.device_address.parse::<SocketAddr>() {
            Ok(a) if a.port() != 0 => Ok(a),
            _ => Err(broken("device_address", "must be ip:port with a port 1..=65535", &self.device_address)),
        }
    }

    /// The local socket address.
    pub fn bind_socket(&self) -> Result<SocketAddr, ConfigError> {
        Ok(SocketAddr::new(self.bind_ip()?, self.port))
    }

    /// The device's socket address.
    pub fn device_socket_addr(&self) -> Result<SocketAddr, ConfigError> {
        self.device_socket()
    }

    /// The bus-independent settings, validated.
    pub fn settings(&self) -> Result<BridgeSettings, ConfigError> {
        if xneck_common::params::check_joint_count(self.joints).is_err() {
            return Err(broken("joints", "must be 1..=8", self.joints));
        }
        if !(self.device_period_ms >= 0.01 && self.device_period_ms <= MAX_DEVICE_PERIOD_MS) {
            return Err(broken("device_period_ms", "must be within 0.01..=1000", self.device_period_ms));
        }
        check_ms("connect_timeout_ms", self.connect_timeout_ms)?;
        check_ms("idle_timeout_ms", self.idle_timeout_ms)?;
        check_ms("hello_interval_ms", self.hello_interval_ms)?;
        if self.watchdog_periods == 0 {
            return Err(broken("watchdog_periods", "must be >= 1", self.watchdog_periods));
        }
        if f64::from(self.watchdog_periods) * self.device_period_ms > MAX_WATCHDOG_S * 1e3 {
            return Err(broken(
                "watchdog_periods",
                "must be at most 3600 s (one hour) of device periods: watchdog_periods * device_period_ms <= 3600000",
                self.watchdog_periods,
            ));
        }
        self.limits().validate(self.safe_tension_n)?;
        let ms = |v: f64| Duration::from_secs_f64(v * 1e-3);
        Ok(BridgeSettings {
            joints: self.joints,
            device_period: ms(self.device_period_ms),
            connect_timeout: ms(self.connect_timeout_ms),
            idle_timeout: ms(self.idle_timeout_ms),
            hello_interval: ms(self.hello_interval_ms),
            watchdog_periods: self.watchdog_periods,
            safe_tension_n: self.safe_tension_n,
            limits: self.limits(),
        })
    }

    /// The range and slew rules applied to commands.
    pub fn limits(&self) -> TensionLimits {
        TensionLimits {
            f_min_n: self.f_min_n,
            f_max_n: self.f_max_n,
            out_of_range: self.out_of_range,
            slew_limit_n_per_s: self.slew_limit_n_per_s,
        }
    }
}

/// What the bridge loop needs, whatever the bus (built by a bus's config, validated there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeSettings {
    /// Joint count the device must report.
    pub joints: usize,
    /// The device's control period.
    pub device_period: Duration,
    /// Longest wait for a controller, then for the first state.
    pub connect_timeout: Duration,
    /// Silence of the device that ends the run (after the first state).
    pub idle_timeout: Duration,
    /// Interval of hellos until the first state.
    pub hello_interval: Duration,
    /// Device periods a state may stay unanswered before the safe tensions go out.
    pub watchdog_periods: u32,
    /// Tensions the host watchdog sends (N).
    pub safe_tension_n: [f64; 2],
    /// Range (clamp or reject) and slew rate of the tensions sent.
    pub limits: TensionLimits,
}
