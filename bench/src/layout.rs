//! The real-time layout a benchmark runs in ([`BenchLayout`]): by default the embedded default
//! experiment's — its plant's settings for the pinging side and the plant, its controller's for
//! the answering side and the controller, its shaper's for the shaper —, else the normal
//! scheduler or the per-side settings of the command line; and how a report words them.

use serde::{Deserialize, Serialize};
use xneck_pingpong::transport::Layout;
use xneck_run::experiment::{DEFAULT_EXPERIMENT, Experiment, ExperimentError};
use xneck_runtime::realtime::{RealtimeGranted, RealtimeOptions};

/// Where a layout's settings come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LayoutKind {
    /// The embedded default experiment's (`experiments/default.toml`): what `xneck run` runs
    /// without a file.
    DefaultExperiment,
    /// The normal scheduler: not pinned, no SCHED_FIFO, memory not locked, no PM QoS request.
    Normal,
    /// The per-side options of the command line, each one not given left off.
    Given,
}

impl LayoutKind {
    /// The name a report gives the layout.
    pub fn name(self) -> &'static str {
        match self {
            Self::DefaultExperiment => "default experiment",
            Self::Normal => "normal scheduler",
            Self::Given => "command line",
        }
    }
}

/// The real-time settings of every side of a benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BenchLayout {
    /// Where they come from.
    pub kind: LayoutKind,
    /// The pinging side of the bare ping-pong, and the plant of the process set.
    pub ping: RealtimeOptions,
    /// The answering side of the bare ping-pong, and the controller of the process set.
    pub echo: RealtimeOptions,
    /// The shaper of the process set (`xneck bench latency`).
    pub shaper: RealtimeOptions,
}

impl BenchLayout {
    /// The layout of `experiment`: its plant's, controller's and shaper's settings.
    pub fn of_experiment(experiment: &Experiment) -> Self {
        Self {
            kind: LayoutKind::DefaultExperiment,
            ping: experiment.plant.realtime,
            echo: experiment.controller_realtime,
            shaper: experiment.shaper.realtime,
        }
    }

    /// The embedded default experiment's layout ([`DEFAULT_EXPERIMENT`], parsed).
    pub fn default_experiment() -> Result<Self, ExperimentError> {
        Ok(Self::of_experiment(&Experiment::from_toml(DEFAULT_EXPERIMENT)?))
    }

    /// Everything on the normal scheduler.
    pub fn normal() -> Self {
        let normal = RealtimeOptions::default();
        Self { kind: LayoutKind::Normal, ping: normal, echo: normal, shaper: normal }
    }

    /// The pinging and answering sides' settings as given; the shaper one SCHED_FIFO priority
    /// below the pinging side ([`crate::latency::shaper_realtime`]).
    pub fn given(ping: RealtimeOptions, echo: RealtimeOptions) -> Self {
        Self { kind: LayoutKind::Given, ping, echo, shaper: crate::latency::shaper_realtime(&ping) }
    }

    /// The bare ping-pong's part of it, as each of its variants reports it.
    pub fn transport(&self) -> Layout {
        Layout { name: self.kind.name().into(), ping: self.ping, echo: self.echo }
    }

    /// `<name>: ping side …; echo side …` (with the shaper: `plant and ping side …; controller
    /// and echo side …; shaper …`), what was asked.
    pub fn text(&self, with_shaper: bool) -> String {
        format!("{}: {}", self.kind.name(), self.sides_text(with_shaper))
    }

    /// [`Self::text`] without the name.
    pub fn sides_text(&self, with_shaper: bool) -> String {
        let sides = if with_shaper {
            vec![
                ("plant and ping side", &self.ping),
                ("controller and echo side", &self.echo),
                ("shaper", &self.shaper),
            ]
        } else {
            vec![("ping side", &self.ping), ("echo side", &self.echo)]
        };
        let sides: Vec<String> =
            sides.into_iter().map(|(who, o)| format!("{who} {}", asked_text(o))).collect();
        sides.join("; ")
    }
}

/// `CPU 1, SCHED_FIFO 50, memory locked, idle wake-up ≤ 0 µs`, or `not pinned, normal
/// scheduler, memory not locked`: what one side asks for.
pub fn asked_text(o: &RealtimeOptions) -> String {
    words(o.cpu, o.fifo_priority, o.lock_memory, o.max_wakeup_latency_us)
}

/// What one side got, in [`asked_text`]'s words, with what was refused.
pub fn granted_text(g: &RealtimeGranted) -> String {
    let mut text = words(g.cpu, g.fifo_priority, g.memory_locked, g.max_wakeup_latency_us);
    if let Some(cpu) = g.idle_poller_cpu {
        text.push_str(&format!(", idle poller on CPU {cpu}"));
    }
    if !g.warnings.is_empty() {
        text.push_str(&format!(" (refused: {})", g.warnings.join("; ")));
    }
    text
}

fn words(cpu: Option<usize>, fifo: Option<u8>, locked: bool, wakeup_us: Option<u32>) -> String {
    let cpu = cpu.map_or("not pinned".to_string(), |c| format!("CPU {c}"));
    let fifo = fifo.map_or("normal scheduler".to_string(), |p| format!("SCHED_FIFO {p}"));
    let lock = if locked { "memory locked" } else { "memory not locked" };
    let idle = wakeup_us.map_or(String::new(), |us| format!(", idle wake-up ≤ {us} µs"));
    format!("{cpu}, {fifo}, {lock}{idle}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_layout_is_the_default_experiments_plant_controller_and_shaper() {
        let experiment = Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap();
        let layout = BenchLayout::default_experiment().unwrap();
        assert_eq!(layout.kind, LayoutKind::DefaultExperiment);
        assert_eq!(layout.ping, experiment.plant.realtime);
        assert_eq!(layout.echo, experiment.controller_realtime);
        assert_eq!(layout.shaper, experiment.shaper.realtime);
        // A changed experiment changes the layout.
        let mut changed = experiment.clone();
        changed.plant.realtime.cpu = Some(7);
        changed.controller_realtime.fifo_priority = Some(12);
        let other = BenchLayout::of_experiment(&changed);
        assert_eq!((other.ping.cpu, other.echo.fifo_priority), (Some(7), Some(12)));
        let t = layout.transport();
        assert_eq!((t.name.as_str(), t.ping, t.echo), ("default experiment", layout.ping, layout.echo));
    }

    #[test]
    fn layouts_are_worded_side_by_side() {
        let ping = RealtimeOptions {
            cpu: Some(1),
            fifo_priority: Some(50),
            lock_memory: true,
            max_wakeup_latency_us: Some(0),
        };
        let echo = RealtimeOptions { fifo_priority: Some(51), ..ping };
        let layout = BenchLayout::given(ping, RealtimeOptions { max_wakeup_latency_us: None, ..echo });
        assert_eq!(
            layout.text(false),
            "command line: ping side CPU 1, SCHED_FIFO 50, memory locked, idle wake-up ≤ 0 µs; \
             echo side CPU 1, SCHED_FIFO 51, memory locked"
        );
        assert!(layout.text(true).ends_with("; shaper not pinned, SCHED_FIFO 49, memory locked"));
        assert_eq!(
            BenchLayout::normal().text(false),
            "normal scheduler: ping side not pinned, normal scheduler, memory not locked; \
             echo side not pinned, normal scheduler, memory not locked"
        );
        let refused = RealtimeGranted {
            cpu: Some(1),
            warnings: vec!["SCHED_FIFO 50 refused: EPERM".into()],
            ..RealtimeGranted::default()
        };
        assert_eq!(
            granted_text(&refused),
            "CPU 1, normal scheduler, memory not locked (refused: SCHED_FIFO 50 refused: EPERM)"
        );
    }
}
