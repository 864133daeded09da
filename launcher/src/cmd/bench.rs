//! `xneck bench transport` (the bare ping-pong) and `xneck bench latency` (the real process set
//! in real time, with the bare ping-pong and UDP in the same invocation). Both write
//! `results/bench-<stamp>/bench.{json,md}` and PNG plots; see `docs/benchmarks.md`.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Duration;
use xneck_bench::latency::{
    LatencyPlan, LatencyVariant, Misses, load_rate_pairs, overheads, run_process_set,
};
use xneck_bench::layout::{BenchLayout, LayoutKind, granted_text};
use xneck_bench::load::{Load, default_hog_cpu};
use xneck_bench::report::{self, BenchReport, TargetCheck, fmt_us};
use xneck_bench::{Machine, seconds, unix_seconds};
use xneck_pingpong::transport::{self, Mode, Transport, TransportPlan, VariantResult};
use xneck_run::experiment::{DEFAULT_EXPERIMENT, Experiment};
use xneck_runtime::ipc::{StopFlag, WaitStrategy};
use xneck_runtime::realtime::RealtimeOptions;

/// `xneck bench …`
#[derive(Debug, Subcommand)]
pub enum BenchCmd {
    /// Bare two-process ping-pong (JointState → TensionCommand) over iceoryx2 with each wait
    /// strategy, UDP loopback, a Unix datagram socket, a bare futex on shared memory and Zenoh
    /// (through two gateways, and peer to peer).
    ///
    /// Without a real-time option both sides run as the default experiment's plant (pinging
    /// side) and controller (answering side) do; `--layout normal` or the per-side options
    /// choose another layout (see `--layout`). The report says each row's layout.
    Transport(TransportArgs),
    /// The real process set in real time per rate and wait strategy, with the bare ping-pong
    /// (iceoryx2, UDP and the bare futex) at the same rates and the host's own timer lateness
    /// on the plant's CPU after each run, in the same invocation.
    ///
    /// Without a real-time option the plant, the controller and the shaper (and the bare
    /// ping-pong's two sides) run as in the default experiment; `--layout normal` or the
    /// per-side options choose another layout (see `--layout`). The report says each row's.
    Latency(LatencyArgs),
}

/// The per-side options, any of which sets the layout from scratch.
const PER_SIDE: [&str; 5] = ["ping_cpu", "echo_cpu", "fifo", "lock_memory", "max_wakeup_latency_us"];

/// A layout asked for by name (`--layout`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LayoutChoice {
    /// The embedded default experiment's (what no layout option at all gives).
    DefaultExperiment,
    /// The normal scheduler for every side: not pinned, no SCHED_FIFO, memory not locked.
    Normal,
}

/// `--layout`'s long help, with the default experiment's settings as this build embeds them.
fn layout_help() -> String {
    let now = BenchLayout::default_experiment()
        .map_or_else(|e| format!("(the embedded experiment does not parse: {e})"), |l| l.sides_text(true));
    format!(
        "The real-time layout of every side when none of --ping-cpu, --echo-cpu, --fifo, \
         --lock-memory, --max-wakeup-latency-us is given.\n\n\
         default-experiment (the default, also with no layout option at all): the layout of the \
         embedded default experiment (experiments/default.toml, what `xneck run` runs without a file): \
         its plant's settings for the pinging side (`bench latency`: the plant and the host timer), \
         its controller's for the answering side (the controller), its shaper's for the shaper. In \
         this build: {now}.\n\n\
         normal: the normal scheduler for every side: not pinned, no SCHED_FIFO, memory not locked, no \
         PM QoS request.\n\n\
         Any of the per-side options instead sets the layout from scratch: what is not given is off \
         (not pinned, the normal scheduler, memory not locked, no request); --layout is not combined \
         with them. The report names each row's layout, what it asked for and what each side got; a \
         refusal (no privilege) is a warning there, and the run goes on."
    )
}

/// The real-time layout of both benchmarks. With no option, the default experiment's; `--layout
/// normal`, the normal scheduler; any per-side option, the layout from scratch.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Real-time layout")]
pub struct RealtimeArgs {
    /// The layout when no per-side option is given: default-experiment (the default: the
    /// embedded default experiment's plant, controller and shaper settings) or normal (the
    /// normal scheduler). Any per-side option below sets the layout from scratch instead.
    #[arg(long, value_enum, long_help = layout_help(), conflicts_with_all = PER_SIDE)]
    layout: Option<LayoutChoice>,
    /// Pin the pinging side (transport) or the plant (latency) to this CPU. Any per-side option
    /// sets the layout from scratch: what is not given is off.
    #[arg(long)]
    ping_cpu: Option<usize>,
    /// Pin the answering side (transport) or the controller (latency) to this CPU.
    #[arg(long)]
    echo_cpu: Option<usize>,
    /// SCHED_FIFO priority for both sides (1..=99); refused without privilege (reported). With
    /// both sides on one CPU the answering side runs one above the pinging side (so it takes
    /// the CPU when pinged): P and P + 1, or 98 and 99 for P = 99.
    #[arg(long)]
    fifo: Option<u8>,
    /// mlockall on both sides.
    #[arg(long)]
    lock_memory: bool,
    /// Bound the CPUs' idle-state wake-up latency (µs, a PM QoS request held by both sides;
    /// 0: idle CPUs poll instead of halting); refused without privilege (reported).
    #[arg(long)]
    max_wakeup_latency_us: Option<u32>,
}

impl RealtimeArgs {
    /// Whether a per-side option is given: the user's layout, from scratch.
    fn any_per_side(&self) -> bool {
        self.ping_cpu.is_some()
            || self.echo_cpu.is_some()
            || self.fifo.is_some()
            || self.lock_memory
            || self.max_wakeup_latency_us.is_some()
    }

    /// The layout these options ask for: the per-side options' if any is given, else the one
    /// `--layout` names, by default the embedded default experiment's.
    fn layout(&self) -> Result<BenchLayout> {
        if self.any_per_side() {
            let (ping, echo) = self.options();
            return Ok(BenchLayout::given(ping, echo));
        }
        match self.layout.unwrap_or(LayoutChoice::DefaultExperiment) {
            LayoutChoice::DefaultExperiment => {
                BenchLayout::default_experiment().context("the embedded default experiment")
            }
            LayoutChoice::Normal => Ok(BenchLayout::normal()),
        }
    }

    /// The per-side options' settings of the pinging and the answering side.
    fn options(&self) -> (RealtimeOptions, RealtimeOptions) {
        let side = |cpu, fifo_priority| RealtimeOptions {
            cpu,
            lock_memory: self.lock_memory,
            fifo_priority,
            max_wakeup_latency_us: self.max_wakeup_latency_us,
        };
        let (mut ping, mut echo) = (side(self.ping_cpu, self.fifo), side(self.echo_cpu, self.fifo));
        if let (Some(p), true) = (self.fifo, ping.shares_cpu_with(&echo)) {
            let above = p.saturating_add(1).min(99);
            (ping.fifo_priority, echo.fifo_priority) = (Some(above - 1), Some(above));
        }
        (ping, echo)
    }
}

/// Options of `xneck bench transport`.
#[derive(Debug, Args)]
pub struct TransportArgs {
    /// Measured seconds per variant.
    #[arg(long, default_value_t = 2.0)]
    duration: f64,
    /// Unmeasured warm-up seconds before each variant.
    #[arg(long, default_value_t = 0.3)]
    warmup: f64,
    /// Periodic rates (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1000.0, 2000.0, 5000.0, 10000.0])]
    rates: Vec<f64>,
    /// Leave out the back-to-back mode.
    #[arg(long)]
    no_back_to_back: bool,
    /// Transports, comma-separated; all by default: iceoryx2/<strategy> (auto, event,
    /// busy-poll, hybrid, waiter-flag, predictive, futex), udp, unix, futex (a bare futex on
    /// shared memory: the limit every other row is compared with), zenoh/gateway (two xneck-gateway
    /// processes between two iceoryx2 domains) and zenoh/peer (Zenoh alone); the Zenoh rows
    /// need `cargo build -p xneck-gateway` (skipped, with the reason, without it).
    #[arg(long, value_delimiter = ',')]
    transports: Vec<String>,
    /// Payload sizes in bytes per direction (0 = the messages as they are; else one of 256,
    /// 1024, 4096, 16384, 65536), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0usize])]
    sizes: Vec<usize>,
    /// Parent directory of the results.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    #[command(flatten)]
    realtime: RealtimeArgs,
}

/// Options of `xneck bench latency`.
#[derive(Debug, Args)]
pub struct LatencyArgs {
    /// Seconds per real run.
    #[arg(long, default_value_t = 5.0)]
    duration: f64,
    /// Control rates (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1000.0, 2000.0, 5000.0, 10000.0])]
    rates: Vec<f64>,
    /// Wait strategies, comma-separated; all by default.
    #[arg(long, value_delimiter = ',')]
    strategies: Vec<String>,
    /// Measured seconds per bare ping-pong variant.
    #[arg(long, default_value_t = 2.0)]
    transport_duration: f64,
    /// What else runs during the process-set sweep, comma-separated; the sweep runs once per
    /// load: quiet (nothing), hog (a busy thread walking 32 MiB on --hog-cpu, SCHED_OTHER nice 0).
    #[arg(long, value_delimiter = ',', default_value = "quiet")]
    load: Vec<String>,
    /// The hog's CPU (default: the highest-numbered CPU the plant is not pinned to).
    #[arg(long)]
    hog_cpu: Option<usize>,
    /// Rounds of the process-set sweep per load, each every rate × strategy once (1..=100):
    /// the targets compare strategies over all rounds, the tables list every run.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    rounds: u32,
    /// Parent directory of the results.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    #[command(flatten)]
    realtime: RealtimeArgs,
}

/// Runs a bench subcommand.
pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd {
        BenchCmd::Transport(a) => transport_cmd(a),
        BenchCmd::Latency(a) => latency_cmd(a),
    }
}

fn out_dir(results: &Path) -> Result<PathBuf> {
    let dir = results.join(format!("bench-{}-{}", unix_seconds(), std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

fn progress(v: &VariantResult) {
    match (&v.skipped, &v.round_trip) {
        (Some(why), _) => eprintln!("  {:<22} {:<13} skipped: {why}", v.transport.name(), v.mode.label()),
        (None, Some(rt)) => eprintln!(
            "  {:<22} {:<13} {:>6} B  round trip p50 {:>7} µs  p99.9 {:>8} µs  max {:>8} µs  ({} exchanges, {} lost)",
            v.transport.name(),
            v.mode.label(),
            v.message_bytes.0,
            fmt_us(rt.percentiles.p50_us),
            fmt_us(rt.percentiles.p999_us),
            fmt_us(rt.percentiles.max_us),
            v.exchanges,
            v.lost
        ),
        (None, None) => eprintln!("  {:<22} {:<13} no exchange measured", v.transport.name(), v.mode.label()),
    }
}

/// "Real-time layout — …": the layout, where it comes from, and what each side was granted.
fn realtime_text(
    layout: &BenchLayout,
    with_shaper: bool,
    granted: &[(String, xneck_runtime::realtime::RealtimeGranted)],
) -> String {
    let source = match layout.kind {
        LayoutKind::DefaultExperiment => {
            "no layout option given: the embedded default experiment's plant, controller and shaper settings"
        }
        LayoutKind::Normal => "--layout normal",
        LayoutKind::Given => "the per-side options given, each one not given off",
    };
    let mut parts: Vec<String> =
        granted.iter().map(|(who, g)| format!("{who} {}", granted_text(g))).collect();
    parts.dedup();
    let granted = if parts.is_empty() { "nothing ran".to_string() } else { parts.join("; ") };
    format!("Real-time layout — {} ({source}). Granted — {granted}.", layout.text(with_shaper))
}

fn transport_notes() -> Vec<String> {
    vec![
        "Round trip = ping sent → answer read back, both stamped with CLOCK_MONOTONIC (`xneck_runtime::ipc::monotonic_ns`); forward = ping sent → echo sending its answer (includes the echo's wake-up); return = that → answer read.".into(),
        "Periodic modes: the pinging side sleeps to absolute deadlines (clock_nanosleep TIMER_ABSTIME) and round trips are recorded with HdrHistogram's coordinated-omission correction (`record_correct` with the period); `raw` columns are without it.".into(),
        "iceoryx2 variants go through xneck's IPC layer (`Outlet::send` copies the payload into shared memory and notifies per the wait strategy; `Inlet::receive_within` waits by it), both sides using the same strategy. Sockets use blocking receives.".into(),
        "zenoh/gateway: the pinging side (default iceoryx2 domain) and the echo (domain `echo`, the other \"host\") use iceoryx2 and wait for their gateway as a split run's loop does (the default strategy, which blocks as `futex` beside a gateway on its CPU); two `xneck-gateway` processes forward the state and the command between the domains over Zenoh on loopback TCP (their CPU is not in the CPU column). zenoh/peer: Zenoh alone, one publisher and subscriber per direction with the gateway's loop-stream settings; CPU is of each whole process (Zenoh's threads included).".into(),
        "Percentiles have HdrHistogram's 3 significant digits.".into(),
    ]
}

fn plan_from(args: &TransportArgs, layout: &BenchLayout) -> Result<TransportPlan> {
    let transports = if args.transports.is_empty() {
        Transport::all()
    } else {
        args.transports.iter().map(|t| Transport::from_name(t)).collect::<Result<_, _>>()?
    };
    let mut modes = Vec::new();
    if !args.no_back_to_back {
        modes.push(Mode::BackToBack);
    }
    modes.extend(args.rates.iter().map(|&rate_hz| Mode::Periodic { rate_hz }));
    Ok(TransportPlan {
        transports,
        modes,
        sizes: args.sizes.clone(),
        duration: seconds(args.duration, "--duration")?,
        warmup: if args.warmup == 0.0 { Duration::ZERO } else { seconds(args.warmup, "--warmup")? },
        ping_realtime: layout.ping,
        echo_realtime: layout.echo,
        layout: layout.kind.name().into(),
        socket_dir: transport::default_socket_dir(),
    })
}

fn granted_of(results: &[VariantResult]) -> Vec<(String, xneck_runtime::realtime::RealtimeGranted)> {
    results
        .iter()
        .take(1)
        .flat_map(|v| {
            [
                ("ping side".to_string(), v.ping_realtime.clone()),
                ("echo side".into(), v.echo.realtime.clone()),
            ]
        })
        .collect()
}

/// The best iceoryx2 strategy at `rate` against UDP, from the natural-size periodic variants.
/// The transport target, checked for every iceoryx2 strategy at `rate`: the best one
/// must have p50 ≤ 12 µs and p99.9 ≤ 100 µs (CO-corrected) and a p50 at least 2× under UDP's
/// in the same run and layout. One row per strategy, so a low p50 with a millisecond tail is not
/// "best".
fn transport_targets(results: &[VariantResult], rate: f64) -> Vec<TargetCheck> {
    let at = |t: &VariantResult| t.payload_size == 0 && t.mode == Mode::Periodic { rate_hz: rate };
    let udp = |of: &VariantResult| {
        results
            .iter()
            .find(|v| at(v) && v.transport == Transport::Udp && v.layout == of.layout)
            .and_then(|v| v.round_trip.as_ref())
            .map(|d| d.percentiles.p50_us)
    };
    let checks: Vec<TargetCheck> = results
        .iter()
        .filter(|v| at(v) && matches!(v.transport, Transport::Iceoryx2(_)))
        .filter_map(|v| Some((v.transport.name(), v.round_trip.as_ref()?.percentiles.clone(), udp(v))))
        .map(|(name, q, udp)| {
            let ratio = udp.map(|u| u / q.p50_us);
            TargetCheck {
                target: format!(
                    "{name} at {rate} Hz: round trip p50 ≤ 12 µs, p99.9 ≤ 100 µs (CO-corrected), p50 ≥ 2× under UDP"
                ),
                measured: format!(
                    "p50 {} µs, p99.9 {} µs, UDP p50 / p50 = {}",
                    fmt_us(q.p50_us),
                    fmt_us(q.p999_us),
                    ratio.map_or("UDP not run".into(), |r| format!("{r:.2}×"))
                ),
                met: ratio.map(|r| q.p50_us <= 12.0 && q.p999_us <= 100.0 && r >= 2.0),
            }
        })
        .collect();
    if checks.is_empty() {
        return vec![TargetCheck {
            target: format!("best iceoryx2 strategy at {rate} Hz: round trip p50 ≤ 12 µs, p99.9 ≤ 100 µs"),
            measured: "no iceoryx2 variant at this rate in this run".into(),
            met: None,
        }];
    }
    checks
}

fn transport_cmd(args: TransportArgs) -> Result<()> {
    let layout = args.realtime.layout()?;
    let plan = plan_from(&args, &layout)?;
    plan.validate()?;
    let mut machine = Machine::describe();
    let dir = out_dir(&args.results)?;
    let stop = StopFlag::on_termination_signals()?;
    eprintln!(
        "bench transport: {} transports × {} modes × {} sizes, {} s each → {}",
        plan.transports.len(),
        plan.modes.len(),
        plan.sizes.len(),
        args.duration,
        dir.display()
    );
    eprintln!("layout: {}", layout.text(false));
    let results = transport::run_plan(&plan, &stop, progress)?;
    machine.finish();
    let files = report::transport_plots(&dir, &results)?;
    let top = args.rates.iter().copied().reduce(f64::max);
    let mut targets = top.map(|r| transport_targets(&results, r)).unwrap_or_default();
    targets.extend(report::limit_targets(&results));
    let report = BenchReport {
        kind: "transport".into(),
        machine,
        layout,
        realtime: realtime_text(&layout, false, &granted_of(&results)),
        notes: transport_notes(),
        targets,
        transport: results,
        latency: Vec::new(),
        overhead: Vec::new(),
        files: files.iter().filter_map(|f| f.file_name().map(PathBuf::from)).collect(),
    };
    report::write(&dir, &report)?;
    println!("{}", report::markdown(&report));
    eprintln!("wrote {}", dir.join("bench.json").display());
    Ok(())
}

fn latency_cmd(args: LatencyArgs) -> Result<()> {
    let strategies: Vec<WaitStrategy> = if args.strategies.is_empty() {
        WaitStrategy::ALL.to_vec()
    } else {
        args.strategies
            .iter()
            .map(|s| WaitStrategy::from_name(s).with_context(|| format!("unknown wait strategy '{s}'")))
            .collect::<Result<_>>()?
    };
    let duration_s = seconds(args.duration, "--duration")?.as_secs_f64();
    let loads = args.load.iter().map(|l| Load::from_name(l)).collect::<Result<Vec<_>, _>>()?;
    let layout = args.realtime.layout()?;
    let hog_cpu = args.hog_cpu.unwrap_or_else(|| default_hog_cpu(layout.ping.cpu));
    let mut machine = Machine::describe();
    let dir = out_dir(&args.results)?;
    let stop = StopFlag::on_termination_signals()?;

    // The bare ping-pong at the same rates, with the same strategies, UDP and the futex limit:
    // same invocation.
    let transports: Vec<Transport> = strategies
        .iter()
        .map(|s| Transport::Iceoryx2(*s))
        .chain([Transport::Udp, Transport::Futex])
        .collect();
    let plan = TransportPlan {
        transports,
        modes: args.rates.iter().map(|&rate_hz| Mode::Periodic { rate_hz }).collect(),
        sizes: vec![0],
        duration: seconds(args.transport_duration, "--transport-duration")?,
        warmup: Duration::from_millis(300),
        ping_realtime: layout.ping,
        echo_realtime: layout.echo,
        layout: layout.kind.name().into(),
        socket_dir: transport::default_socket_dir(),
    };
    eprintln!("bench latency → {}\nlayout: {}\nbare ping-pong:", dir.display(), layout.text(true));
    let bare = transport::run_plan(&plan, &stop, progress)?;

    eprintln!("process set ({} s per run):", duration_s);
    let plan = LatencyPlan {
        loads: loads.clone(),
        rounds: args.rounds,
        hog_cpu,
        rates: args.rates.clone(),
        strategies,
        duration_s,
        layout,
        runs_dir: dir.join("runs"),
        executable: std::env::current_exe()?,
    };
    let runs = run_process_set(&plan, &stop, |v| {
        eprintln!(
            "  {:<5} {:>6} Hz {:<12} {}: round trip p50 {} µs p99.9 {} µs, deadline misses {} of {}",
            v.load.name(),
            v.rate_hz,
            v.strategy.name(),
            v.outcome,
            v.round_trip.as_ref().map_or("–".into(), |q| fmt_us(q.p50_us)),
            v.round_trip.as_ref().map_or("–".into(), |q| fmt_us(q.p999_us)),
            v.deadline_misses.map_or("–".into(), |n| n.to_string()),
            v.states_published.map_or("–".into(), |n| n.to_string()),
        );
    })?;
    machine.finish();
    // The bare ping-pong runs quiet: the overhead compares quiet runs only.
    let quiet: Vec<LatencyVariant> = runs.iter().filter(|r| r.load == Load::Quiet).cloned().collect();
    let overhead = overheads(&quiet, &bare);
    let top = args.rates.iter().copied().reduce(f64::max);
    let mut targets = load_targets(&runs);
    targets.extend(auto_targets(&runs, &bare));
    targets.extend(report::loop_limit_targets(&runs, &bare));
    if let Some(top) = top {
        for (load, _) in load_rate_pairs(&runs).into_iter().filter(|&(_, rate)| rate == top) {
            for &strategy in &plan.strategies {
                let Some(misses) = Misses::of(&runs, load, top, strategy) else { continue };
                targets.push(TargetCheck {
                    target: format!(
                        "{top} Hz, all processes, {duration_s} s, {}: deadline misses < 0.1 % ({})",
                        load.name(),
                        strategy.name()
                    ),
                    measured: misses.text(),
                    met: misses.ratio().map(|q| q < 0.001),
                });
            }
        }
        targets.extend(transport_targets(&bare, top));
        for o in overhead.iter().filter(|o| o.rate_hz == top) {
            targets.push(TargetCheck {
                target: format!(
                    "loop overhead over the bare ping-pong ≤ 20 % at p50 ({top} Hz, {})",
                    o.strategy.name()
                ),
                measured: format!(
                    "{} vs {} µs = {:+.0} %",
                    fmt_us(o.xneck_p50_us),
                    fmt_us(o.bare_p50_us),
                    o.overhead_percent
                ),
                met: Some(o.overhead_percent <= 20.0),
            });
        }
    }
    let mut notes = transport_notes();
    notes.push(format!(
        "Process set: the embedded default experiment (2-X arm, computed-torque control of alpha2) with plant.rate_hz = controller.rate_hz = the rate, plant.duration_s = {duration_s}, and `wait` = the strategy for plant, controller and recorder; each run's files are under `runs/`."
    ));
    notes.push("Loop round trip = state published → its answer received by the plant, which waits for it by the same strategy and stamps it into its next state (`answer_received_ns`); ticks without an answer in time are deadline misses, counted apart. The recorder polls its streams every millisecond (no writer notifies it); how far it lags is each run's `record_lag`.".into());
    notes.push("Overhead compares that round trip's p50 with the bare iceoryx2 ping-pong's p50 at the same rate and strategy, measured in this invocation.".into());
    if loads.contains(&Load::Hog) {
        notes.push(format!(
            "Load hog: a thread of the bench walking a 32 MiB buffer on CPU {hog_cpu} (SCHED_OTHER, nice 0), from before a load's first run to after its last; the bare ping-pong runs quiet."
        ));
    }
    let mut files = report::transport_plots(&dir, &bare)?;
    files.extend(report::latency_plots(&dir, &runs)?);
    let mut granted = granted_of(&bare);
    if let Some(r) = runs.first() {
        granted.extend(r.processes.iter().filter_map(|p| Some((p.name.to_string(), p.realtime.clone()?))));
    }
    let report = BenchReport {
        kind: "latency".into(),
        machine,
        layout,
        realtime: realtime_text(&layout, true, &granted),
        notes,
        transport: bare,
        latency: runs,
        overhead,
        targets,
        files: files.iter().filter_map(|f| f.file_name().map(PathBuf::from)).collect(),
    };
    report::write(&dir, &report)?;
    println!("{}", report::markdown(&report));
    eprintln!("wrote {}", dir.join("bench.json").display());
    Ok(())
}

/// The targets of the default experiment at 1 kHz (its own wait strategy), over every round:
/// ≤ 0.1 % deadline misses quiet, ≤ 0.5 % under the hog.
fn load_targets(runs: &[LatencyVariant]) -> Vec<TargetCheck> {
    let Ok(default) = Experiment::from_toml(DEFAULT_EXPERIMENT) else { return Vec::new() };
    load_rate_pairs(runs)
        .into_iter()
        .filter(|&(_, rate)| rate == 1000.0)
        .filter_map(|(load, rate)| {
            let misses = Misses::of(runs, load, rate, default.wait)?;
            let limit = match load {
                Load::Quiet => 0.001,
                Load::Hog => 0.005,
            };
            Some(TargetCheck {
                target: format!(
                    "1000 Hz default experiment ({}), {}: deadline misses ≤ {} %",
                    default.wait.name(),
                    load.name(),
                    limit * 100.0
                ),
                measured: misses.text(),
                met: misses.ratio().map(|q| q <= limit),
            })
        })
        .collect()
}

/// `auto`'s targets at every rate of the run: in the process set, no more deadline misses
/// than `event` under the same load (summed over the rounds, which interleave the two); bare,
/// a round-trip p50 at least 2× under UDP's, the two sides together using at most one core.
/// Only where the run has what the check compares.
fn auto_targets(runs: &[LatencyVariant], bare: &[VariantResult]) -> Vec<TargetCheck> {
    let mut checks = Vec::new();
    for (load, rate) in load_rate_pairs(runs) {
        let (Some(auto), Some(event)) = (
            Misses::of(runs, load, rate, WaitStrategy::Auto),
            Misses::of(runs, load, rate, WaitStrategy::Event),
        ) else {
            continue;
        };
        let rounds = if auto.per_round.len() > 1 {
            format!(", {} rounds", auto.per_round.len())
        } else {
            String::new()
        };
        checks.push(TargetCheck {
            target: format!(
                "{rate} Hz, {}: auto's deadline misses ≤ event's (same run{rounds})",
                load.name()
            ),
            measured: format!("auto {}, event {}", auto.text(), event.text()),
            met: auto.total.zip(event.total).map(|((a, _), (e, _))| a <= e),
        });
    }
    let periodic_at =
        |t: &VariantResult, rate_hz: f64| t.payload_size == 0 && t.mode == Mode::Periodic { rate_hz };
    for auto in
        bare.iter().filter(|v| v.payload_size == 0 && v.transport == Transport::Iceoryx2(WaitStrategy::Auto))
    {
        let Mode::Periodic { rate_hz } = auto.mode else { continue };
        let Some(udp) = bare
            .iter()
            .find(|u| periodic_at(u, rate_hz) && u.transport == Transport::Udp && u.layout == auto.layout)
        else {
            continue;
        };
        let (Some(a), Some(u)) = (auto.round_trip.as_ref(), udp.round_trip.as_ref()) else { continue };
        let cores = if auto.measured_s > 0.0 {
            let (ping, echo) = (auto.ping_cpu, auto.echo.cpu);
            (ping.user_s + ping.system_s + echo.user_s + echo.system_s) / auto.measured_s
        } else {
            f64::NAN
        };
        let ratio = u.percentiles.p50_us / a.percentiles.p50_us;
        checks.push(TargetCheck {
            target: format!("{rate_hz} Hz bare: auto's round-trip p50 ≥ 2× under UDP's, at ≤ 1 core of CPU"),
            measured: format!(
                "auto {} µs, UDP {} µs: {ratio:.2}×; CPU {:.0} % of a core (ping + echo)",
                fmt_us(a.percentiles.p50_us),
                fmt_us(u.percentiles.p50_us),
                cores * 100.0
            ),
            met: Some(ratio >= 2.0 && cores <= 1.0),
        });
    }
    checks
}

/// Options of the hidden echo process.
#[derive(Debug, Args)]
pub struct EchoArgs {
    /// The variant, as JSON ([`transport::EchoSpec`]).
    #[arg(long)]
    spec: String,
}

/// The answering side of the ping-pong (started by `xneck bench`).
pub fn echo(args: EchoArgs) -> Result<()> {
    Ok(transport::echo_main(&args.spec)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(ping_cpu: Option<usize>, echo_cpu: Option<usize>, fifo: Option<u8>) -> RealtimeArgs {
        RealtimeArgs {
            layout: None,
            ping_cpu,
            echo_cpu,
            fifo,
            lock_memory: false,
            max_wakeup_latency_us: None,
        }
    }

    /// `xneck bench <words>`, parsed.
    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(subcommand)]
        bench: BenchCmd,
    }

    /// The layout `xneck bench transport <words>` and `xneck bench latency <words>` resolve
    /// to (the same for both), or clap's refusal.
    fn layout_of(words: &[&str]) -> Result<BenchLayout, String> {
        use clap::Parser as _;
        let parse = |sub: &str| {
            let cli = Cli::try_parse_from(["bench", sub].iter().chain(words)).map_err(|e| e.to_string())?;
            let realtime = match cli.bench {
                BenchCmd::Transport(a) => a.realtime,
                BenchCmd::Latency(a) => a.realtime,
            };
            realtime.layout().map_err(|e| format!("{e:#}"))
        };
        let (transport, latency) = (parse("transport")?, parse("latency")?);
        assert_eq!(transport, latency, "{words:?}");
        Ok(transport)
    }

    #[test]
    fn with_no_layout_option_the_bench_runs_in_the_default_experiments_layout() {
        let experiment = Experiment::from_toml(DEFAULT_EXPERIMENT).unwrap();
        for words in [&[][..], &["--layout", "default-experiment"], &["--rates", "1000"]] {
            let layout = layout_of(words).unwrap();
            assert_eq!(layout.kind, LayoutKind::DefaultExperiment, "{words:?}");
            // The plant's settings for the pinging side, the controller's for the answering side.
            assert_eq!(layout.ping, experiment.plant.realtime);
            assert_eq!(layout.echo, experiment.controller_realtime);
            assert_eq!(layout.shaper, experiment.shaper.realtime);
        }
        // What experiments/default.toml asks for today, as a reader of its report sees it.
        let layout = layout_of(&[]).unwrap();
        assert!(layout.ping.fifo_priority.is_some() && layout.ping.lock_memory, "{layout:?}");
        assert!(
            layout.text(false).starts_with("default experiment: ping side CPU "),
            "{}",
            layout.text(false)
        );
    }

    #[test]
    fn a_per_side_option_sets_the_layout_from_scratch() {
        let layout = layout_of(&["--fifo", "50"]).unwrap();
        assert_eq!(layout.kind, LayoutKind::Given);
        let fifo_only = RealtimeOptions { fifo_priority: Some(50), ..RealtimeOptions::default() };
        assert_eq!((layout.ping, layout.echo), (fifo_only, fifo_only), "the rest is off, not the default's");
        assert_eq!(layout.shaper.fifo_priority, Some(49));
        let layout = layout_of(&["--lock-memory"]).unwrap();
        assert_eq!(layout.kind, LayoutKind::Given);
        assert_eq!((layout.ping.fifo_priority, layout.ping.cpu, layout.ping.lock_memory), (None, None, true));
        let layout = layout_of(&["--ping-cpu", "0", "--echo-cpu", "0", "--fifo", "20"]).unwrap();
        assert_eq!((layout.ping.fifo_priority, layout.echo.fifo_priority), (Some(20), Some(21)));
        assert_eq!(layout_of(&["--max-wakeup-latency-us", "0"]).unwrap().ping.max_wakeup_latency_us, Some(0));
    }

    #[test]
    fn layout_normal_is_the_normal_scheduler_and_excludes_the_per_side_options() {
        assert_eq!(layout_of(&["--layout", "normal"]).unwrap(), BenchLayout::normal());
        assert_eq!(BenchLayout::normal().ping, RealtimeOptions::default());
        for per_side in
            [&["--fifo", "50"][..], &["--lock-memory"], &["--ping-cpu", "1"], &["--echo-cpu", "1"]]
        {
            for layout in ["normal", "default-experiment"] {
                let words: Vec<&str> = ["--layout", layout].iter().chain(per_side).copied().collect();
                let e = layout_of(&words).unwrap_err();
                assert!(e.contains("cannot be used with"), "{words:?}: {e}");
            }
        }
        assert!(layout_of(&["--layout", "pinned"]).unwrap_err().contains("invalid value"));
    }

    #[test]
    fn on_one_cpu_the_answering_side_runs_one_priority_above_the_pinging_side() {
        let fifo = |a: RealtimeArgs| {
            let (ping, echo) = a.options();
            (ping.fifo_priority, echo.fifo_priority)
        };
        assert_eq!(fifo(args(Some(1), Some(1), Some(50))), (Some(50), Some(51)));
        assert_eq!(fifo(args(Some(1), Some(1), Some(99))), (Some(98), Some(99)));
        assert_eq!(fifo(args(Some(0), Some(1), Some(50))), (Some(50), Some(50)));
        assert_eq!(fifo(args(None, None, Some(50))), (Some(50), Some(50)));
        assert_eq!(fifo(args(Some(1), Some(1), None)), (None, None));
    }
}
