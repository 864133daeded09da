//! Experiment files: what each process of a run does, validated as a whole, and the same
//! experiment in one process ([`Experiment::offline`]): no IPC, no wall clock, deterministic —
//! a lockstep run of the process set reproduces it bit for bit.

pub use crate::error::ExperimentError;
use crate::hosts::{HostConfig, Placement};
pub use crate::kind::ExperimentKind;
use crate::params::{ModelSection, ParamsRole, ResolvedParams, ResolvedRoles, RoleParams};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use xneck_bridge::config::{ConfigError, UdpPlantConfig};
use xneck_bridge::device::FakeDeviceConfig;
use xneck_bridge::dynamixel::config::{BusConfigError, DynamixelBridgeConfig, DynamixelConfig};
use xneck_bridge::dynamixel::fake::{BusImpairment, FakeDynamixelConfig};
use xneck_bridge::dynamixel::twin::BusTwin;
use xneck_common::inversion::InversionSettings;
use xneck_common::{Output, with_joints};
use xneck_controller::{ControllerConfig, ControllerError};
use xneck_controller_node::control::{ControllerInversion, ControllerProcessConfig};
pub use xneck_offline::experiment::{ClosedLoopVerdict, ExperimentParts, FlexibleOutcome, OfflineRun};
use xneck_plant::config::{Pacing, PlantConfig, PlantKind, PlantModel};
use xneck_plant::excitation::ExcitationConfig;
use xneck_plant::sensors::SensorConfig;
use xneck_runtime::ipc::WaitStrategy;
use xneck_runtime::ipc::max_run_id_len;
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::realtime::RealtimeOptions;
use xneck_runtime::services::RunServices;

/// What the launcher adds to an experiment's name to make the run id: `-<unix seconds>-<pid>`
/// (10 digits, a pid of up to 7).
pub const RUN_ID_SUFFIX_LEN: usize = 19;
use xneck_shaper::ShaperError;
use xneck_shaper::reference::ReferenceConfig;
use xneck_shaper::tool_move::ToolMoveConfig;
use xneck_shaper_node::reference::{ShaperInversion, ShaperMode, ShaperProcessConfig, ShaperProcessError};

/// The experiment `xneck run` uses without an argument.
pub const DEFAULT_EXPERIMENT: &str = include_str!("../../experiments/default.toml");

/// Settings of the shaper process (the move itself is `[reference]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShaperSection {
    /// Reference samples published ahead of the plant (1..=32). Default 8.
    pub lead: u64,
    /// CPU pinning, locked memory, SCHED_FIFO of the shaper process. Default none.
    pub realtime: RealtimeOptions,
}

impl Default for ShaperSection {
    fn default() -> Self {
        Self { lead: ShaperProcessConfig::default().lead, realtime: RealtimeOptions::default() }
    }
}

/// One experiment file: what each process runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Experiment {
    /// Short name; the run id starts with it.
    pub name: String,
    /// computed-torque (default), open-loop or flexible-load.
    pub kind: ExperimentKind,
    /// How every process waits for its input. Default auto.
    pub wait: WaitStrategy,
    /// How long the processes may take to connect and report ready (ms). Default 10000;
    /// 100..=600000 (at most ten minutes).
    pub ready_timeout_ms: u64,
    /// never (default) or on-failure: restart a controller or shaper that dies.
    pub restart: RestartPolicy,
    /// Restarts allowed per run with `restart = "on-failure"`. Default 3.
    pub max_restarts: u32,
    /// The plant process; its `params` is the world's parameter file.
    pub plant: PlantConfig,
    /// The model the controller and the shaper's inversion are designed on (`params`: its
    /// parameter file). Default: the embedded defaults.
    pub model: ModelSection,
    /// The control law.
    pub controller: ControllerConfig,
    /// The reference move the shaper publishes.
    pub reference: ReferenceConfig,
    /// The tool move the shaper publishes (flexible-load only). Default Table I's case 1.
    pub tool_move: ToolMoveConfig,
    /// The shaper process.
    pub shaper: ShaperSection,
    /// Real-time settings of the controller process (the plant's are in `[plant.realtime]`).
    pub controller_realtime: RealtimeOptions,
    /// `plant.kind = "udp"`: the bridge's link (addresses, watchdog, tension limits). Its
    /// `joints`, `device_period_ms` and `wait` come from `[plant]` and `wait`.
    pub bridge: UdpPlantConfig,
    /// `plant.kind = "udp"`: run the fake device too, with these settings (impairments, seed,
    /// `[fake_device.plant]` watchdog and real time). Its arm and pacing come from `[plant]`,
    /// its addresses from `[bridge]`.
    /// Default: none (a real device is on the other end).
    pub fake_device: Option<FakeDeviceConfig>,
    /// `plant.kind = "dynamixel"`: the bus (serial port, baud, the servos winding the tendons,
    /// the sensor boards; `docs/dynamixel.md`). The bridge loop's keys come from `[bridge]`.
    pub dynamixel: DynamixelConfig,
    /// `plant.kind = "dynamixel"`: run the fake bus too (`xneck-fake-dynamixel`), with these
    /// settings; its arm and pacing come from `[plant]`, its devices from `[dynamixel]`, where
    /// `port` is the path of the link it makes to its pty. Default: none (a real bus).
    pub fake_dynamixel: Option<FakeDynamixelSection>,
    /// Computed-torque experiments: control a stand-in row for `controller.output` (which
    /// must be the section's `target`) by stable inversion with preview; `[reference]` is the
    /// target's quintic move (docs/inversion.md). Default: none.
    pub inversion: Option<InversionSettings>,
    /// Open-loop experiments: the tension sequence the controller role plays instead of a
    /// control law (an identification excitation, `docs/identification.md`), through any plant
    /// kind. Without it an open-loop plant applies `plant.open_loop_tension_n` alone. Default: none.
    pub excitation: Option<ExcitationConfig>,
    /// A run split over hosts: `[hosts.<name>]` tables naming the roles each runs and how its
    /// gateway reaches the others (`docs/distributed.md`). Default: none, every process here.
    pub hosts: BTreeMap<String, HostConfig>,
}

/// What `xneck run` does when the controller or the shaper dies during a run (the plant is
/// the clock: its end is the run's end).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Stop the run; the summary names the process.
    #[default]
    Never,
    /// Start it again (up to `max_restarts` times); the plant's watchdog holds safe tensions
    /// meanwhile.
    OnFailure,
}

/// One process `xneck run` starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Launch {
    /// Its role (named in reports).
    pub role: ProcessRole,
    /// The executable and subcommand that run it.
    pub program: Program,
    /// Its settings file (TOML).
    pub config: String,
    /// The role whose parameter set it is handed (`--params`): the world's or the model's;
    /// `None`: it takes none.
    pub params: Option<ParamsRole>,
    /// Takes part in the ready/start/stop protocol (the fake device speaks only UDP).
    pub supervised: bool,
    /// The iceoryx2 domain of its host in a run split over hosts (`--ipc-domain`); `None`: the
    /// machine's default domain.
    pub ipc_domain: Option<String>,
}

/// What a [`Launch`] starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Program {
    /// This `xneck` executable's hidden subcommand.
    Xneck(&'static str),
    /// The gateway between hosts: the `xneck-gateway` executable (its own crate, it links Zenoh).
    Gateway,
}

impl Launch {
    /// The stem of its settings and report files in the run directory: the role, or
    /// `gateway-<host>` for a host's gateway.
    pub fn file_stem(&self) -> String {
        match (self.role, &self.ipc_domain) {
            (ProcessRole::Gateway, Some(host)) => format!("gateway-{host}"),
            (role, _) => role.to_string(),
        }
    }
}

impl Default for Experiment {
    fn default() -> Self {
        Self {
            name: String::new(),
            kind: ExperimentKind::default(),
            wait: WaitStrategy::default(),
            ready_timeout_ms: 10_000,
            restart: RestartPolicy::Never,
            max_restarts: 3,
            plant: PlantConfig::default(),
            model: ModelSection::default(),
            controller: ControllerConfig::default(),
            reference: ReferenceConfig::default(),
            tool_move: ToolMoveConfig::default(),
            shaper: ShaperSection::default(),
            controller_realtime: RealtimeOptions::default(),
            bridge: UdpPlantConfig::default(),
            fake_device: None,
            dynamixel: DynamixelConfig::default(),
            fake_dynamixel: None,
            inversion: None,
            excitation: None,
            hosts: BTreeMap::new(),
        }
    }
}

impl Experiment {
    /// Parses and validates; errors name the field.
    pub fn from_toml(text: &str) -> Result<Self, ExperimentError> {
        let experiment: Self = toml::from_str(text)?;
        experiment.validate()?;
        Ok(experiment)
    }

    /// Checks every section and the rules between them; errors name the key as written in the
    /// experiment file (`plant.answer_timeout_ms`), also for a rule of a process's settings
    /// derived from it.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        self.plant
            .validate()
            .map_err(|e| ExperimentError::setting(format!("plant.{}", e.field), e.rule, e.value))?;
        self.controller_config().validate().map_err(|e| match e {
            ControllerError::InvalidSetting { field, rule, value } => {
                ExperimentError::setting(self.controller_key(field), rule, value)
            }
            other => ExperimentError::Controller(other),
        })?;
        self.shaper_config().validate().map_err(|e| match e {
            ShaperProcessError::Setting { field, rule } => {
                ExperimentError::rule(self.shaper_key(field), rule)
            }
            ShaperProcessError::Shaper(e) => self.move_error(e),
            other => ExperimentError::Shaper { section: self.shaper_move_section(), source: other },
        })?;
        // The run id is `<name>-<unix seconds>-<pid>` (at most 19 more characters), and with
        // `[hosts]` a host's domain adds `.<host>`: together within what fits this user's iceoryx2
        // root (`max_run_id_len`, at most `MAX_RUN_ID_LEN`).
        let id_len = max_run_id_len();
        let host_len = self.hosts.keys().map(|h| h.len() + 1).max().unwrap_or(0);
        let names_len = id_len.saturating_sub(RUN_ID_SUFFIX_LEN);
        let max_len = names_len.saturating_sub(host_len.min(names_len.saturating_sub(1)));
        if self.name.is_empty() || self.name.len() > max_len || RunServices::new(&self.name).is_err() {
            return Err(ExperimentError::value(
                "name",
                format!("'{}'", self.name),
                format!(
                    "use 1 to {max_len} characters from [A-Za-z0-9_-] ({names_len}, less one and the longest \
                     host name with [hosts]: the run id and host make iceoryx2's file names)"
                ),
            ));
        }
        let flexible = self.kind == ExperimentKind::FlexibleLoad;
        if flexible != (self.plant.model == PlantModel::FlexibleLoad) {
            return Err(ExperimentError::Together {
                first: "kind = \"flexible-load\"",
                second: "plant.model = \"flexible-load\"",
            });
        }
        if flexible {
            self.plant.flexible.validate().map_err(ExperimentError::Flexible)?;
        }
        if !flexible && self.controller.rate_hz != self.plant.rate_hz {
            return Err(ExperimentError::value(
                "controller.rate_hz",
                self.controller.rate_hz,
                format!("must equal `plant.rate_hz` {} (one command per state)", self.plant.rate_hz),
            ));
        }
        self.validate_open_loop()?;
        if self.plant.kind == PlantKind::Udp {
            if !self.answers_states() {
                return Err(ExperimentError::NeedsComputedTorque {
                    setting: "plant.kind = \"udp\"",
                    why: " or an `[excitation]` (the bridge forwards tension commands only)",
                });
            }
            self.bridge_config().validate().map_err(|e| broken_setting(bridge_key(e.field), e))?;
            if let Some(device) = self.fake_device_config()? {
                device.validate().map_err(|e| broken_setting(fake_device_key(e.field), e))?;
            }
        }
        if self.plant.kind == PlantKind::Dynamixel {
            if !self.answers_states() {
                return Err(ExperimentError::NeedsComputedTorque {
                    setting: "plant.kind = \"dynamixel\"",
                    why: " or an `[excitation]` (the bridge forwards tension commands only)",
                });
            }
            self.bridge_config().validate().map_err(|e| broken_setting(bridge_key(e.field), e))?;
            self.dynamixel_bridge_config().validate().map_err(broken_bus_setting)?;
            if let Some(fake) = self.fake_dynamixel_config() {
                fake.validate().map_err(|e| {
                    let key = match e.key.split_once('.') {
                        Some(("plant", field)) => bridge_key(field).replace("bridge.", "plant."),
                        Some(("impair", _)) => format!("fake_dynamixel.{}", e.key),
                        _ if e.key.starts_with("dynamixel") => e.key.clone(),
                        _ => format!("fake_dynamixel.{}", e.key),
                    };
                    broken_bus_setting(BusConfigError { key, ..e })
                })?;
            }
        }
        if let Some(inversion) = &self.inversion {
            self.validate_inversion(inversion)?;
        }
        if !(100..=600_000).contains(&self.ready_timeout_ms) {
            return Err(ExperimentError::value(
                "ready_timeout_ms",
                self.ready_timeout_ms,
                "must be within 100..=600000",
            ));
        }
        self.placement()?;
        Ok(())
    }

    /// An open-loop experiment has its tensions from the plant (`plant.open_loop_tension_n`) or
    /// from the controller role playing `[excitation]`: one of the two. Only it may have
    /// sensors other than exact (the offline twin of a closed loop reads exact states).
    fn validate_open_loop(&self) -> Result<(), ExperimentError> {
        let open_loop = self.kind == ExperimentKind::OpenLoop;
        let step = self.plant.open_loop_tension_n.is_some();
        match (open_loop, step, &self.excitation) {
            (true, true, Some(_)) | (true, false, None) => {
                return Err(ExperimentError::rule(
                    "kind",
                    "\"open-loop\" needs either `plant.open_loop_tension_n` (the plant alone) or \
                     `[excitation]` (played by the controller role), not both",
                ));
            }
            (false, true, _) => {
                return Err(ExperimentError::Together {
                    first: "kind = \"open-loop\"",
                    second: "plant.open_loop_tension_n",
                });
            }
            (false, false, Some(_)) => {
                return Err(ExperimentError::rule("excitation", "needs `kind = \"open-loop\"`"));
            }
            _ => {}
        }
        if let Some(excitation) = &self.excitation {
            excitation
                .validate(self.plant.f_min_n, self.plant.f_max_n)
                .map_err(|e| ExperimentError::setting(e.field, e.rule, e.value))?;
        }
        if !open_loop && self.plant.sensors != SensorConfig::default() {
            return Err(ExperimentError::rule(
                "plant.sensors",
                "applies to open-loop experiments only (the offline twin of a closed loop reads \
                 exact states)",
            ));
        }
        Ok(())
    }

    /// The controller role answers the plant's states: with the control law, or playing the
    /// excitation.
    pub fn answers_states(&self) -> bool {
        self.kind == ExperimentKind::ComputedTorque || self.excitation.is_some()
    }

    /// The roles of the ready/start/stop protocol this experiment runs.
    pub fn roles(&self) -> Vec<ProcessRole> {
        let mut roles = vec![ProcessRole::Plant];
        if self.kind != ExperimentKind::OpenLoop {
            roles.push(ProcessRole::Shaper);
        }
        if self.answers_states() {
            roles.push(ProcessRole::Controller);
        }
        roles
    }

    /// Where the roles run: `None` without `[hosts]` (all here, one iceoryx2 domain).
    pub fn placement(&self) -> Result<Option<Placement>, ExperimentError> {
        if self.hosts.is_empty() {
            return Ok(None);
        }
        let lockstep = self.plant.pacing == Pacing::Lockstep;
        Placement::new(&self.hosts, self.kind, lockstep, &self.roles(), self.ready_timeout_ms).map(Some)
    }

    /// The rules of `[inversion]` and between it and the other sections.
    fn validate_inversion(&self, inversion: &InversionSettings) -> Result<(), ExperimentError> {
        if self.kind != ExperimentKind::ComputedTorque {
            return Err(ExperimentError::NeedsComputedTorque { setting: "[inversion]", why: "" });
        }
        with_joints!(self.plant.joints, N => inversion.validate::<N>())
            .map_err(ExperimentError::Inversion)?;
        let target: Output = inversion.target.parse().map_err(ExperimentError::Inversion)?;
        if target != self.controller.output {
            return Err(ExperimentError::value(
                "inversion.target",
                &inversion.target,
                format!(
                    "must be `controller.output` {} (the output the run controls)",
                    self.controller.output
                ),
            ));
        }
        Ok(())
    }

    /// The experiment key a field of [`Self::controller_config`] comes from.
    fn controller_key(&self, field: &str) -> String {
        match (field, self.plant.pacing) {
            ("reference_wait_ms", Pacing::Lockstep) => "plant.answer_timeout_ms".into(),
            ("reference_wait_ms", Pacing::RealTime) => "plant.rate_hz".into(),
            (field, _) => format!("controller.{field}"),
        }
    }

    /// The experiment key a field of [`Self::shaper_config`] comes from.
    fn shaper_key(&self, field: &str) -> String {
        match field {
            "output" => "controller.output".into(),
            "rate_hz" => "plant.rate_hz".into(),
            // `xneck run` derives the poll interval from the lead.
            "poll_states_us" => "shaper.lead".into(),
            "inversion" => "inversion".into(),
            "f_min_n" => "controller.f_min_n".into(),
            field => format!("shaper.{field}"),
        }
    }

    /// A rule of the move's settings broken: its key in the experiment file when it is one of
    /// the section's own (a nested one, such as the shaping's mode, keeps the section).
    fn move_error(&self, e: ShaperError) -> ExperimentError {
        let section = self.shaper_move_section();
        let own = match self.kind {
            ExperimentKind::FlexibleLoad => &["target_m", "max_velocity_m_s", "max_accel_m_s2"][..],
            _ => {
                &["target_deg", "move_time_s", "max_velocity_deg_s", "max_acceleration_deg_s2", "jerk_time_s"]
            }
        };
        match e.field() {
            Some(field) if own.contains(&field) => {
                ExperimentError::Move { key: format!("{section}.{field}"), source: e }
            }
            _ => ExperimentError::Shaper { section, source: ShaperProcessError::Shaper(e) },
        }
    }

    /// The section of the move the shaper plans.
    fn shaper_move_section(&self) -> &'static str {
        match self.kind {
            ExperimentKind::FlexibleLoad => "tool_move",
            _ => "reference",
        }
    }

    /// What the plant process runs (its parameters come as `--params`).
    pub fn plant_config(&self) -> PlantConfig {
        PlantConfig { wait: self.loop_wait(ProcessRole::Plant), params: None, ..self.plant.clone() }
    }

    /// The plant and the controller (or the bridge and the controller) are pinned to one CPU of
    /// one host: a host that stops that vCPU stops the whole loop, which then catches up,
    /// instead of one half of it (docs/benchmarks.md, "One vCPU for the loop").
    pub fn loop_shares_a_cpu(&self) -> bool {
        let plant_side = self.plant_side_realtime();
        let one_host = match self.placement() {
            Ok(None) => true,
            Ok(Some(p)) => p.host_of(ProcessRole::Plant) == p.host_of(ProcessRole::Controller),
            Err(_) => false,
        };
        one_host && plant_side.shares_cpu_with(&self.controller_realtime)
    }

    /// How the loop's process `role` (plant or bridge side, controller) waits for its partner:
    /// `wait`, except that `auto` blocks as `futex` beside the writer it waits for
    /// ([`WaitStrategy::beside_its_writer`]): the partner on one host, pinned to the same CPU;
    /// in a split run, its host's gateway (which writes what crosses) pinned to its CPU.
    pub fn loop_wait(&self, role: ProcessRole) -> WaitStrategy {
        let own = match role {
            ProcessRole::Controller => &self.controller_realtime,
            _ => self.plant_side_realtime(),
        };
        let beside_its_writer = match self.placement() {
            Ok(Some(p)) if p.host_of(ProcessRole::Plant) != p.host_of(ProcessRole::Controller) => {
                p.host(p.host_of(role)).is_some_and(|h| own.shares_cpu_with(&h.gateway_realtime))
            }
            _ => self.loop_shares_a_cpu(),
        };
        if beside_its_writer { self.wait.beside_its_writer() } else { self.wait }
    }

    /// The real-time settings of the loop's plant side: the plant, or the bridge of a device.
    fn plant_side_realtime(&self) -> &RealtimeOptions {
        match self.plant.kind {
            PlantKind::Udp | PlantKind::Dynamixel => &self.bridge.realtime,
            _ => &self.plant.realtime,
        }
    }

    /// What the controller process runs. In real time a reference later than a quarter period
    /// is not waited for (the shaper runs ahead; it is late only when starved).
    pub fn controller_config(&self) -> ControllerProcessConfig {
        let reference_wait_ms = match self.plant.pacing {
            Pacing::Lockstep => self.plant.answer_timeout_ms,
            Pacing::RealTime => 250.0 / self.plant.rate_hz,
        };
        ControllerProcessConfig {
            controller: self.controller.clone(),
            reference_wait_ms,
            wait: self.loop_wait(ProcessRole::Controller),
            realtime: self.controller_realtime,
            inversion: self.inversion.as_ref().map(|settings| ControllerInversion {
                settings: settings.clone(),
                target_deg: self.reference.target_deg,
            }),
            excitation: self.excitation.clone(),
        }
    }

    /// What the bridge runs (`plant.kind = "udp"`).
    pub fn bridge_config(&self) -> UdpPlantConfig {
        UdpPlantConfig {
            joints: self.plant.joints,
            device_period_ms: 1e3 / self.plant.rate_hz,
            wait: self.loop_wait(ProcessRole::Plant),
            ..self.bridge.clone()
        }
    }

    /// What the bridge on a Dynamixel bus runs (`plant.kind = "dynamixel"`): `[bridge]`'s loop
    /// settings, `[dynamixel]`, the pacing of `[plant]`.
    pub fn dynamixel_bridge_config(&self) -> DynamixelBridgeConfig {
        DynamixelBridgeConfig {
            bridge: self.bridge_config(),
            dynamixel: self.dynamixel.clone(),
            pacing: self.plant.pacing,
        }
    }

    /// What the fake Dynamixel bus runs, if the experiment has one: the arm and pacing of
    /// `[plant]`, the devices of `[dynamixel]`.
    pub fn fake_dynamixel_config(&self) -> Option<FakeDynamixelConfig> {
        let own = self.fake_dynamixel.as_ref()?;
        Some(FakeDynamixelConfig {
            plant: PlantConfig { params: None, ..self.plant.clone() },
            dynamixel: self.dynamixel.clone(),
            host_timeout_ms: own.host_timeout_ms,
            idle_timeout_ms: own.idle_timeout_ms,
            pace_bytes: own.pace_bytes,
            fast_sync_read: own.fast_sync_read,
            seed: own.seed,
            impair: own.impair,
        })
    }

    /// What the fake device runs, if the experiment has one: the arm and pacing of `[plant]`,
    /// the addresses the bridge expects.
    pub fn fake_device_config(&self) -> Result<Option<FakeDeviceConfig>, ExperimentError> {
        let Some(device) = &self.fake_device else { return Ok(None) };
        let bridge = self.bridge_config();
        let at = bridge.device_socket_addr().map_err(ExperimentError::Bridge)?;
        let own = &device.plant;
        Ok(Some(FakeDeviceConfig {
            plant: PlantConfig {
                watchdog_periods: own.watchdog_periods,
                safe_tension_n: own.safe_tension_n,
                realtime: own.realtime,
                params: None,
                ..self.plant.clone()
            },
            bind_address: at.ip().to_string(),
            port: at.port(),
            host_address: format!("{}:{}", bridge.bind_address, bridge.port),
            ..device.clone()
        }))
    }

    /// The processes of one host's part of run `run_id` (`host`: a name of `[hosts]`; `None`:
    /// the whole run on this host): its gateway first, then its roles in [`Self::launches`]'s
    /// order, in the host's iceoryx2 domain.
    pub fn launches_on(&self, host: Option<&str>, run_id: &str) -> Result<Vec<Launch>, ExperimentError> {
        let (Some(host), Some(placement)) = (host, self.placement()?) else { return self.launches() };
        let gateway = Launch {
            role: ProcessRole::Gateway,
            program: Program::Gateway,
            config: toml::to_string(&placement.gateway_config(host, run_id))?,
            params: None,
            supervised: false,
            ipc_domain: Some(host.to_string()),
        };
        let roles = self.launches()?.into_iter().filter(|l| placement.host_of(l.role) == host);
        Ok(std::iter::once(gateway)
            .chain(roles.map(|l| Launch { ipc_domain: Some(host.to_string()), ..l }))
            .collect())
    }

    /// The processes of a run, in start order: inlets before outlets, so the plant (or the
    /// bridge) comes after its partners; a fake device first, as it waits for the bridge.
    pub fn launches(&self) -> Result<Vec<Launch>, ExperimentError> {
        let supervised = |role, subcommand, config, params| Launch {
            role,
            program: Program::Xneck(subcommand),
            config,
            params,
            supervised: true,
            ipc_domain: None,
        };
        let mut launches = Vec::new();
        if self.plant.kind == PlantKind::Udp
            && let Some(device) = self.fake_device_config()?
        {
            let config = toml::to_string(&device)?;
            launches.push(Launch {
                role: ProcessRole::Device,
                program: Program::Xneck("__fake-device"),
                config,
                params: Some(ParamsRole::Plant),
                supervised: false,
                ipc_domain: None,
            });
        }
        if self.plant.kind == PlantKind::Dynamixel
            && let Some(fake) = self.fake_dynamixel_config()
        {
            launches.push(Launch {
                role: ProcessRole::Device,
                program: Program::Xneck("__fake-dynamixel"),
                config: toml::to_string(&fake)?,
                params: Some(ParamsRole::Plant),
                supervised: false,
                ipc_domain: None,
            });
        }
        if self.kind != ExperimentKind::OpenLoop {
            launches.push(supervised(
                ProcessRole::Shaper,
                "__shaper",
                toml::to_string(&self.shaper_config())?,
                Some(ParamsRole::Model),
            ));
        }
        if self.answers_states() {
            launches.push(supervised(
                ProcessRole::Controller,
                "__controller",
                toml::to_string(&self.controller_config())?,
                Some(ParamsRole::Model),
            ));
        }
        launches.push(match self.plant.kind {
            PlantKind::Sim => supervised(
                ProcessRole::Plant,
                "__plant",
                toml::to_string(&self.plant_config())?,
                Some(ParamsRole::Plant),
            ),
            // The bridge forwards tensions: no model (the device behind it has the world's).
            PlantKind::Udp => {
                supervised(ProcessRole::Plant, "__bridge", toml::to_string(&self.bridge_config())?, None)
            }
            PlantKind::Dynamixel => supervised(
                ProcessRole::Plant,
                "__bridge-dynamixel",
                toml::to_string(&self.dynamixel_bridge_config())?,
                None,
            ),
        });
        Ok(launches)
    }

    /// What the shaper process runs.
    pub fn shaper_config(&self) -> ShaperProcessConfig {
        ShaperProcessConfig {
            mode: match self.kind {
                ExperimentKind::FlexibleLoad => ShaperMode::ToolPose,
                _ => ShaperMode::Reference,
            },
            output: self.controller.output.to_string(),
            rate_hz: self.plant.rate_hz,
            lead: self.shaper.lead,
            reference: self.reference,
            tool_move: self.tool_move,
            wait: self.wait,
            poll_states_us: match (self.kind, self.plant.pacing) {
                (ExperimentKind::ComputedTorque, Pacing::RealTime) => {
                    (self.shaper.lead as f64 / self.plant.rate_hz / 2.0 * 1e6) as u64
                }
                _ => 0,
            },
            realtime: self.shaper.realtime,
            inversion: self.inversion.as_ref().map(|settings| ShaperInversion {
                settings: settings.clone(),
                joints: self.plant.joints,
                f_min_n: self.controller.f_min_n,
            }),
        }
    }
}

/// The experiment key a field of [`Experiment::bridge_config`] comes from.
fn bridge_key(field: &str) -> String {
    match field {
        "joints" => "plant.joints".into(),
        "device_period_ms" => "plant.rate_hz".into(),
        field => format!("bridge.{field}"),
    }
}

/// The experiment key a field of [`Experiment::fake_device_config`] comes from: its own, its
/// watchdog's, the addresses of `[bridge]`, else the arm and pacing of `[plant]`.
fn fake_device_key(field: &str) -> String {
    match field {
        "host_timeout_ms" | "resend_timeout_ms" | "impair_send" | "impair_receive" => {
            format!("fake_device.{field}")
        }
        "watchdog_periods" | "safe_tension_n" => format!("fake_device.plant.{field}"),
        "bind_address" | "port" => "bridge.device_address".into(),
        "host_address" => "bridge.bind_address".into(),
        field => format!("plant.{field}"),
    }
}

/// The fake Dynamixel bus's own keys (`[fake_dynamixel]`): the rest comes from `[plant]` and
/// `[dynamixel]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FakeDynamixelSection {
    /// Longest wait for the bridge's first instruction (ms). Default 10000; (0, 3600000].
    pub host_timeout_ms: f64,
    /// After the first instruction, this long without one ends the fake bus (ms). Default
    /// 2000; (0, 3600000].
    pub idle_timeout_ms: f64,
    /// Pace each packet by its bytes at the baud rate plus the return delay. Default true.
    pub pace_bytes: bool,
    /// The devices answer Fast Sync Read (false: they ignore it, as an older firmware would).
    /// Default true.
    pub fast_sync_read: bool,
    /// Seed of the impairments. Default 0.
    pub seed: u64,
    /// Dropped replies, damaged CRCs, an Alert. Default none.
    pub impair: BusImpairment,
}

impl Default for FakeDynamixelSection {
    fn default() -> Self {
        let d = FakeDynamixelConfig::default();
        Self {
            host_timeout_ms: d.host_timeout_ms,
            idle_timeout_ms: d.idle_timeout_ms,
            pace_bytes: d.pace_bytes,
            fast_sync_read: d.fast_sync_read,
            seed: d.seed,
            impair: d.impair,
        }
    }
}

/// A Dynamixel setting that breaks its rule; its key is already the experiment's.
fn broken_bus_setting(e: BusConfigError) -> ExperimentError {
    ExperimentError::Setting { key: e.key, rule: e.rule.into(), value: e.value }
}

/// A bridge or fake-device setting that breaks its rule, named by its experiment key.
fn broken_setting(key: String, e: ConfigError) -> ExperimentError {
    ExperimentError::Setting { key, rule: e.rule.into(), value: e.value }
}

impl Experiment {
    /// The parameter sets of the world (`plant.params`) and the model (`model.params`), read
    /// from `dir` (the experiment file's directory) when relative; the embedded defaults for a
    /// role without a file. The error names the key and the path.
    pub fn role_params(&self, dir: &Path) -> Result<ResolvedRoles, ExperimentError> {
        Ok(ResolvedRoles {
            plant: ResolvedParams::read(ParamsRole::Plant, self.plant.params.as_deref(), dir)?,
            model: ResolvedParams::read(ParamsRole::Model, self.model.params.as_deref(), dir)?,
        })
    }

    /// The experiment in this process, deterministically ([`xneck_offline::experiment`]), on
    /// the world `params.plant` under the model `params.model`: what a lockstep run of the
    /// process set reproduces bit for bit (through a Dynamixel bus: to 1e-12 rad, the bus's
    /// quantization applied by [`BusTwin`]).
    pub fn offline(&self, params: &RoleParams) -> Result<OfflineRun, ExperimentError> {
        self.validate()?;
        let parts = ExperimentParts {
            plant: &self.plant,
            controller: &self.controller,
            reference: &self.reference,
            tool_move: &self.tool_move,
            inversion: self.inversion.as_ref(),
            excitation: self.excitation.as_ref(),
        };
        if self.plant.kind == PlantKind::Dynamixel {
            // The bus's encoder counts, velocity estimate and current units, as the bridge and
            // the fake bus apply them: a lockstep run through them equals this to 1e-12 rad.
            let mut bus = BusTwin::new(&self.dynamixel_bridge_config()).map_err(broken_bus_setting)?;
            return Ok(xneck_offline::experiment::run_through(&parts, params, &mut bus)?);
        }
        Ok(xneck_offline::experiment::run(&parts, params)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(text: &str) -> String {
        let text = format!("name = \"test\"\n{text}");
        format!("{:#}", Experiment::from_toml(&text).unwrap_err())
    }

    #[test]
    fn errors_name_the_key_of_the_experiment_file() {
        let cases = [
            // Lockstep runs hand the plant's answer time-out to the controller as its reference wait.
            (
                "[plant]\nanswer_timeout_ms = 1e30\n",
                "invalid `plant.answer_timeout_ms`: must be at most 60000",
            ),
            ("[plant]\nduration_s = 86400.001\n", "invalid `plant.duration_s`: must be at most 86400"),
            ("[plant]\nrate_hz = 20000.0\n", "invalid `plant.rate_hz`: must be within 1..=10000"),
            ("[controller]\nkp_per_s2 = -1.0\n", "invalid `controller.kp_per_s2`: must be >= 0"),
            ("[shaper]\nlead = 33\n", "invalid `shaper.lead`: must be 1..=32"),
            ("ready_timeout_ms = 600001\n", "invalid `ready_timeout_ms` 600001: must be within 100..=600000"),
            (
                "[reference]\nprofile = \"quintic\"\nmove_time_s = 1e30\n",
                "invalid `reference.move_time_s`: move_time_s must be within 0..=86400",
            ),
            (
                "[reference]\njerk_time_s = 10.5\n",
                "invalid `reference.jerk_time_s`: jerk_time_s must be within",
            ),
            (
                "kind = \"flexible-load\"\n[plant]\nmodel = \"flexible-load\"\n[tool_move]\nmax_accel_m_s2 = 1e9\n",
                "invalid `tool_move.max_accel_m_s2`: max_accel_m_s2 must be within 0..=10000",
            ),
            (
                "[plant]\nkind = \"udp\"\n[bridge]\nidle_timeout_ms = 1e30\n",
                "invalid `bridge.idle_timeout_ms`: must be within (0, 3600000] ms",
            ),
            (
                "[plant]\nkind = \"udp\"\n[bridge]\nwatchdog_periods = 4000000\n",
                "invalid `bridge.watchdog_periods`: must be at most 3600 s",
            ),
            (
                "[plant]\nkind = \"udp\"\n[fake_device]\nresend_timeout_ms = 1e30\n",
                "invalid `fake_device.resend_timeout_ms`: must be within (0, 3600000] ms",
            ),
            (
                "[plant]\nkind = \"udp\"\n[fake_device.impair_send]\nlatency_ms = 1000.5\n",
                "invalid `fake_device.impair_send`: must be within 0..=1000 (got latency_ms = 1000.5)",
            ),
            (
                "[plant]\nkind = \"udp\"\n[fake_device.plant]\nwatchdog_periods = 3600001\n",
                "invalid `fake_device.plant.watchdog_periods`: must be at most 3600 s",
            ),
            (
                "[plant]\nkind = \"dynamixel\"\n[dynamixel]\nbaud = 4500000\n",
                "invalid `dynamixel.baud`: must be one of Dynamixel's baud rates",
            ),
            (
                "[plant]\nkind = \"dynamixel\"\n[[dynamixel.actuators]]\nid = 3\ntendon = \"left\"\n",
                "invalid `dynamixel.actuators`: every tendon needs an actuator",
            ),
            (
                "[plant]\nkind = \"dynamixel\"\n[bridge]\nwatchdog_periods = 0\n",
                "invalid `bridge.watchdog_periods`: must be >= 1",
            ),
            (
                "[plant]\nkind = \"dynamixel\"\n[fake_dynamixel]\nidle_timeout_ms = 0\n",
                "invalid `fake_dynamixel.idle_timeout_ms`: must be within (0, 3600000] ms",
            ),
            (
                "[plant]\nkind = \"dynamixel\"\n[fake_dynamixel.impair]\ndrop_reply = 2.0\n",
                "invalid `fake_dynamixel.impair.drop_reply`: must be within 0..=1",
            ),
        ];
        for (text, expected) in cases {
            let e = error_of(text);
            assert!(e.contains(expected), "{text}: expected {expected:?} in {e:?}");
            assert!(!e.contains("reference_wait_ms"), "{e}");
        }
    }

    #[test]
    fn a_dynamixel_experiment_starts_the_fake_bus_then_the_bridge_on_the_bus() {
        for file in [
            include_str!("../../experiments/ctc_alpha2_dynamixel.toml"),
            include_str!("../../experiments/ctc_alpha2_dynamixel_lockstep.toml"),
        ] {
            let experiment = Experiment::from_toml(file).unwrap();
            let launches = experiment.launches().unwrap();
            let programs: Vec<_> = launches.iter().map(|l| (l.role, l.program)).collect();
            assert_eq!(
                programs,
                [
                    (ProcessRole::Device, Program::Xneck("__fake-dynamixel")),
                    (ProcessRole::Shaper, Program::Xneck("__shaper")),
                    (ProcessRole::Controller, Program::Xneck("__controller")),
                    (ProcessRole::Plant, Program::Xneck("__bridge-dynamixel")),
                ]
            );
            let bridge: DynamixelBridgeConfig = toml::from_str(&launches[3].config).unwrap();
            let fake: FakeDynamixelConfig = toml::from_str(&launches[0].config).unwrap();
            assert_eq!(
                (bridge.pacing, fake.plant.pacing),
                (experiment.plant.pacing, experiment.plant.pacing)
            );
            assert_eq!(bridge.dynamixel.port, fake.dynamixel.port, "the bridge opens the fake's link");
            assert_eq!(bridge.bridge.device_period_ms, 1.0);
            bridge.validate().unwrap();
            fake.validate().unwrap();
        }
    }

    #[test]
    fn an_excitation_is_an_open_loop_experiment_played_by_the_controller_role() {
        let step = "[[excitation.steps]]\ntension_n = [20.0, 10.0]\nhold_s = 1.0\n";
        let open_loop = format!("kind = \"open-loop\"\n{step}");
        let experiment = Experiment::from_toml(&format!("name = \"t\"\n{open_loop}")).unwrap();
        assert_eq!(experiment.roles(), [ProcessRole::Plant, ProcessRole::Controller]);
        let launches: Vec<_> = experiment.launches().unwrap().into_iter().map(|l| l.role).collect();
        assert_eq!(launches, [ProcessRole::Controller, ProcessRole::Plant]);
        assert_eq!(experiment.controller_config().excitation, experiment.excitation);
        let cases = [
            (step.to_string(), "invalid `excitation`: needs `kind = \"open-loop\"`"),
            ("kind = \"open-loop\"\n".into(), "either `plant.open_loop_tension_n`"),
            (
                format!("{open_loop}[plant]\nopen_loop_tension_n = [20.0, 10.0]\n"),
                "either `plant.open_loop_tension_n` (the plant alone) or `[excitation]`",
            ),
            (
                format!("{open_loop}[plant]\nf_max_n = 15.0\n"),
                "invalid `excitation.steps[0].tension_n`: must be within [0, 15] N (got 20)",
            ),
            (
                "[plant.sensors]\nencoder_counts_per_rev = 4096\n".into(),
                "invalid `plant.sensors`: applies to open-loop experiments only",
            ),
            (
                format!("{open_loop}[plant.sensors]\ntension_noise_n = -0.1\n"),
                "invalid `plant.sensors.tension_noise_n`",
            ),
        ];
        for (text, expected) in cases {
            let e = error_of(&text);
            assert!(e.contains(expected), "{text}: expected {expected:?} in {e:?}");
        }
        // Through the bridge too: it forwards the player's commands like the controller's.
        let udp = format!("name = \"t\"\n{open_loop}[plant]\nkind = \"udp\"\n");
        assert!(Experiment::from_toml(&udp).is_ok());
    }

    #[test]
    fn a_loop_on_one_cpu_blocks_where_auto_would_spin_and_the_controller_runs_above_the_plant() {
        let default = Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap();
        assert!(default.loop_shares_a_cpu());
        assert_eq!(default.wait, WaitStrategy::Auto);
        assert_eq!(default.plant_config().wait, WaitStrategy::Futex);
        assert_eq!(default.controller_config().wait, WaitStrategy::Futex);
        assert_eq!(default.shaper_config().wait, WaitStrategy::Auto, "the shaper is not in the loop");
        assert!(default.controller_realtime.fifo_priority > default.plant.realtime.fifo_priority);
        // A strategy asked for by name is kept.
        let hybrid = Experiment { wait: WaitStrategy::Hybrid, ..default.clone() };
        assert_eq!(hybrid.controller_config().wait, WaitStrategy::Hybrid);
        let split = Experiment {
            controller_realtime: RealtimeOptions { cpu: Some(0), ..default.controller_realtime },
            ..default.clone()
        };
        assert!(!split.loop_shares_a_cpu());
        assert_eq!(split.plant_config().wait, WaitStrategy::Auto);
        // The same CPU number on two hosts is two CPUs.
        let mut hosts =
            Experiment::from_toml(include_str!("../../experiments/split_controller.toml")).unwrap();
        let cpu1 = RealtimeOptions { cpu: Some(1), ..RealtimeOptions::default() };
        (hosts.plant.realtime, hosts.controller_realtime) = (cpu1, cpu1);
        assert!(!hosts.loop_shares_a_cpu());
        // Split: each loop process waits for its host's gateway, pinned beside it as shipped.
        let shipped = Experiment::from_toml(include_str!("../../experiments/split_controller.toml")).unwrap();
        assert_eq!(shipped.plant_config().wait, WaitStrategy::Futex);
        assert_eq!(shipped.controller_config().wait, WaitStrategy::Futex);
        let mut apart = shipped.clone();
        apart.hosts.get_mut("rt-pc").unwrap().gateway_realtime.cpu = Some(0);
        assert_eq!(apart.controller_config().wait, WaitStrategy::Auto);
        assert_eq!(apart.plant_config().wait, WaitStrategy::Futex);
        // The bridge plays the plant's part.
        let bridge = Experiment::from_toml(
            "name = \"b\"\ncontroller_realtime = { cpu = 1 }\n[plant]\nkind = \"udp\"\n[bridge]\nrealtime = { cpu = 1 }\n",
        )
        .unwrap();
        assert!(bridge.loop_shares_a_cpu());
        assert_eq!(bridge.bridge_config().wait, WaitStrategy::Futex);
    }

    #[test]
    fn inversion_settings_are_checked_against_the_other_sections() {
        let base =
            "[controller]\noutput = \"alpha1\"\n[reference]\nprofile = \"quintic\"\ntarget_deg = 5.0\n";
        assert!(Experiment::from_toml(&format!("name = \"t\"\n{base}[inversion]\n")).is_ok());
        let cases = [
            (format!("{base}[inversion]\npreview_s = 2.0\n"), "`preview_s`: must be within 0..=1 s"),
            (
                format!("{base}[inversion]\nouter_ki_per_s = -1.0\n"),
                "`outer_ki_per_s`: must be within 0..=100",
            ),
            (format!("{base}[inversion]\nvia = \"beta\"\n"), "invalid output `beta`"),
            (
                format!("{base}[inversion]\ntarget = \"alpha2\"\n"),
                "`inversion.target` alpha2: must be `controller.output`",
            ),
            (
                "[controller]\noutput = \"alpha1\"\n[inversion]\n".to_string(),
                "invalid `inversion`: needs mode reference and a quintic move",
            ),
        ];
        for (text, expected) in cases {
            let e = error_of(&text);
            assert!(e.contains(expected), "{text}: expected {expected:?} in {e:?}");
        }
    }

    #[test]
    fn keys_of_derived_settings_are_the_experiment_keys_they_come_from() {
        let mut experiment = Experiment::default();
        assert_eq!(experiment.controller_key("reference_wait_ms"), "plant.answer_timeout_ms");
        assert_eq!(experiment.controller_key("kd_per_s"), "controller.kd_per_s");
        experiment.plant.pacing = Pacing::RealTime;
        assert_eq!(experiment.controller_key("reference_wait_ms"), "plant.rate_hz");
        assert_eq!(experiment.shaper_key("rate_hz"), "plant.rate_hz");
        assert_eq!(experiment.shaper_key("output"), "controller.output");
        assert_eq!(experiment.shaper_key("poll_states_us"), "shaper.lead");
        assert_eq!(experiment.shaper_key("lead"), "shaper.lead");
    }

    #[test]
    fn the_excitation_experiments_play_the_default_excitation() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments");
        for file in
            ["identify_excitation.toml", "identify_excitation_lockstep.toml", "identify_excitation_udp.toml"]
        {
            let text = std::fs::read_to_string(format!("{dir}/{file}")).unwrap();
            let experiment = Experiment::from_toml(&text).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(experiment.excitation, Some(ExcitationConfig::default()), "{file}");
            assert_eq!(experiment.plant.duration_s, ExcitationConfig::default().duration_s(), "{file}");
        }
    }
}
