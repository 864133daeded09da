//! The report files of `xneck bench`: `bench.json` (everything), `bench.md` (the tables) and PNG
//! plots (latency CCDFs on log axes, round trip and period jitter over time).

use super::latency::{LatencyVariant, Overhead};
use super::layout::{BenchLayout, granted_text};
use super::{BenchError, Machine};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use xneck_pingpong::transport::{Layout, Mode, Transport, VariantResult};
use xneck_record::plot::{Curve, LogPanel, save_log_png};
use xneck_runtime::latency::{Distribution, Percentiles};

/// One latency target of the project, as measured (never asserted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetCheck {
    /// The target.
    pub target: String,
    /// What was measured, with the variant.
    pub measured: String,
    /// Met, missed, or `None` when this run did not measure it.
    pub met: Option<bool>,
}

/// Everything one `xneck bench` invocation measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// `transport` or `latency`.
    pub kind: String,
    /// Where and how.
    pub machine: Machine,
    /// The real-time layout every row asked for (each row says so too: a bare row's `layout`,
    /// a real run's `layout`, with what each side got).
    pub layout: BenchLayout,
    /// Real-time scheduling: the layout, what was asked and what was granted, in words.
    pub realtime: String,
    /// Statements every reader needs (corrections applied, what a figure includes).
    pub notes: Vec<String>,
    /// The bare ping-pong variants.
    pub transport: Vec<VariantResult>,
    /// The real runs (`xneck bench latency`).
    pub latency: Vec<LatencyVariant>,
    /// xneck's loop over the bare ping-pong.
    pub overhead: Vec<Overhead>,
    /// The latency targets, measured.
    pub targets: Vec<TargetCheck>,
    /// Files written beside `bench.json`.
    pub files: Vec<PathBuf>,
}

fn p(d: &Option<Distribution>, f: impl Fn(&Percentiles) -> f64) -> String {
    d.as_ref().map_or("–".into(), |d| fmt_us(f(&d.percentiles)))
}

/// Microseconds with 3 significant digits.
pub fn fmt_us(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn opt_us(v: Option<f64>) -> String {
    v.map_or("–".into(), fmt_us)
}

/// The markdown of `report`.
pub fn markdown(report: &BenchReport) -> String {
    let m = &report.machine;
    let mut s = String::new();
    let _ = writeln!(s, "# xneck bench {} — {}\n", report.kind, m.started_utc);
    let _ = writeln!(s, "Command: `{}`\n", m.command);
    let _ = writeln!(
        s,
        "Machine: {} cores ({}), kernel {}, CPU governor {}, load average at start {} / at end {}. {}\n",
        m.cores,
        m.cpu_model.as_deref().unwrap_or("model unknown"),
        m.kernel,
        m.governor.as_deref().unwrap_or("not exposed"),
        m.load_average_start,
        m.load_average_end,
        report.realtime
    );
    for note in &report.notes {
        let _ = writeln!(s, "- {note}");
    }
    if !report.transport.is_empty() {
        let _ = writeln!(s, "\n## Bare ping-pong (JointState → TensionCommand)\n");
        let _ = writeln!(
            s,
            "Round trip in µs (periodic: coordinated-omission corrected; `raw p99.9` without); forward and \
             return one-way p50 in µs; × futex: p50 over the `futex` row's of the same mode and size (the \
             limit, same invocation); CPU in % of one core while measuring (ping thread / echo process).\n"
        );
        let _ = writeln!(
            s,
            "| transport | mode | bytes | exchanges | p50 | × futex | p90 | p99 | p99.9 | p99.99 | max | raw p99.9 | fwd p50 | ret p50 | lost | CPU ping/echo | notifies skipped |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for v in &report.transport {
            if let Some(why) = &v.skipped {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | skipped: {why} ||||||||||||||",
                    v.transport.name(),
                    v.mode.label(),
                    v.message_bytes.0
                );
                continue;
            }
            let cpu = |c: &super::CpuTime| {
                if v.measured_s > 0.0 {
                    format!("{:.0}", (c.user_s + c.system_s) / v.measured_s * 100.0)
                } else {
                    "–".into()
                }
            };
            let _ = writeln!(
                s,
                "| {} | {} | {}/{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {}/{} |",
                v.transport.name(),
                v.mode.label(),
                v.message_bytes.0,
                v.message_bytes.1,
                v.exchanges,
                p(&v.round_trip, |x| x.p50_us),
                over_futex(v, &report.transport),
                p(&v.round_trip, |x| x.p90_us),
                p(&v.round_trip, |x| x.p99_us),
                p(&v.round_trip, |x| x.p999_us),
                p(&v.round_trip, |x| x.p9999_us),
                p(&v.round_trip, |x| x.max_us),
                if v.coordinated_omission_corrected {
                    p(&v.round_trip_uncorrected, |x| x.p999_us)
                } else {
                    "=".into()
                },
                p(&v.forward, |x| x.p50_us),
                p(&v.back, |x| x.p50_us),
                v.lost,
                cpu(&v.ping_cpu),
                cpu(&v.echo.cpu),
                v.ping_notifies_skipped,
                v.echo.notifies_skipped,
            );
        }
        transport_layout_table(&mut s, &report.transport);
    }
    if !report.latency.is_empty() {
        let _ = writeln!(s, "\n## The process set (plant, controller, shaper, recorder) in real time\n");
        let _ = writeln!(
            s,
            "Round trip: state published → its answer received by the plant (ticks without one in time are \
             the misses, not in it); answer: state published → answer \
             published (controller wake-up + read + control step); jitter: |tick interval − period| of the \
             plant's states. µs; CPU s (user+system) per process over the whole run; steal: the \
             hypervisor's steal time per CPU during the run (ms, cpu0+cpu1+…; misses follow it); in \
             stalls: the misses in runs of misses lasting ≥ 1 ms (how many such runs), a stall of the \
             host or of a process rather than a late wake-up.\n"
        );
        let _ = writeln!(
            s,
            "| load | round | rate | strategy | states | misses | in stalls | miss % | steal ms | RT p50 | RT p99 | RT p99.9 | RT max | answer p50 | answer p99.9 | jitter p50 | jitter p99.9 | jitter max | CPU s (user+sys) |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for v in &report.latency {
            let cpu: Vec<String> = v
                .processes
                .iter()
                .map(|c| format!("{} {:.2}+{:.2}", c.name, c.cpu_user_s, c.cpu_system_s))
                .collect();
            let rt = |f: fn(&xneck_record::LatencySummary) -> f64| opt_us(v.round_trip.as_ref().map(f));
            let an = |f: fn(&xneck_record::LatencySummary) -> f64| opt_us(v.answer.as_ref().map(f));
            let ji = |f: fn(&xneck_record::LatencySummary) -> f64| opt_us(v.period_jitter.as_ref().map(f));
            let _ = writeln!(
                s,
                "| {} | {} | {} Hz | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                v.load.name(),
                v.round + 1,
                v.rate_hz,
                v.strategy.name(),
                v.states_published.map_or("–".into(), |n| n.to_string()),
                v.deadline_misses.map_or("–".into(), |n| n.to_string()),
                v.stalls.map_or("–".into(), |(runs, misses)| format!("{misses} ({runs})")),
                v.deadline_miss_ratio.map_or("–".into(), |r| format!("{:.3}", r * 100.0)),
                v.host_steal.as_ref().map_or("–".into(), |h| {
                    h.per_cpu_ms.iter().map(|ms| format!("{ms:.0}")).collect::<Vec<_>>().join("+")
                }),
                rt(|x| x.p50_us),
                rt(|x| x.p99_us),
                rt(|x| x.p999_us),
                rt(|x| x.max_us),
                an(|x| x.p50_us),
                an(|x| x.p999_us),
                ji(|x| x.p50_us),
                ji(|x| x.p999_us),
                ji(|x| x.max_us),
                cpu.join(", "),
            );
        }
        late_states_table(&mut s, &report.latency);
        latency_layout_table(&mut s, &report.latency);
    }
    if !report.latency.is_empty() {
        let _ = writeln!(
            s,
            "\n## Best strategy per load and rate (fewest deadline misses, then lowest round-trip p50)\n"
        );
        let _ = writeln!(s, "| load | rate | best | misses | miss % | RT p50 | RT p99.9 |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|");
        for v in best_per_load_and_rate(&report.latency) {
            let rt = |f: fn(&xneck_record::LatencySummary) -> f64| opt_us(v.round_trip.as_ref().map(f));
            let _ = writeln!(
                s,
                "| {} | {} Hz | {} | {} | {} | {} | {} |",
                v.load.name(),
                v.rate_hz,
                v.strategy.name(),
                v.deadline_misses.map_or("–".into(), |n| n.to_string()),
                v.deadline_miss_ratio.map_or("–".into(), |r| format!("{:.3}", r * 100.0)),
                rt(|x| x.p50_us),
                rt(|x| x.p999_us),
            );
        }
    }
    if !report.overhead.is_empty() {
        let _ = writeln!(s, "\n## xneck's loop over the bare ping-pong (p50 round trip, same run)\n");
        let _ = writeln!(s, "| rate | strategy | bare µs | xneck µs | overhead |");
        let _ = writeln!(s, "|---|---|---|---|---|");
        for o in &report.overhead {
            let _ = writeln!(
                s,
                "| {} Hz | {} | {} | {} | {:+.0} % |",
                o.rate_hz,
                o.strategy.name(),
                fmt_us(o.bare_p50_us),
                fmt_us(o.xneck_p50_us),
                o.overhead_percent
            );
        }
    }
    if !report.targets.is_empty() {
        let _ = writeln!(s, "\n## Targets (measured, not asserted)\n");
        let _ = writeln!(
            s,
            "Every ratio compares rows of this invocation in one layout ({}).\n",
            report.layout.kind.name()
        );
        let _ = writeln!(s, "| target | measured | verdict |");
        let _ = writeln!(s, "|---|---|---|");
        for t in &report.targets {
            let verdict = match t.met {
                Some(true) => "met",
                Some(false) => "**missed**",
                None => "not measured",
            };
            let _ = writeln!(s, "| {} | {} | {verdict} |", t.target, t.measured);
        }
    }
    if !report.files.is_empty() {
        let _ = writeln!(
            s,
            "\nPlots: {}",
            report.files.iter().map(|f| format!("`{}`", f.display())).collect::<Vec<_>>().join(", ")
        );
    }
    s
}

/// [`save_log_png`], its failure a report error.
fn save_log(path: &Path, width: u32, panels: &[LogPanel]) -> Result<(), BenchError> {
    save_log_png(path, width, panels).map_err(|e| BenchError::Report(e.to_string()))
}

/// CCDF panels of the natural-size variants, one per mode; a timeline of the fastest periodic
/// mode; p50/p99.9 against payload size when several sizes ran. Returns the files written.
pub fn transport_plots(dir: &Path, variants: &[VariantResult]) -> Result<Vec<PathBuf>, BenchError> {
    let mut files = Vec::new();
    let natural: Vec<&VariantResult> =
        variants.iter().filter(|v| v.payload_size == 0 && v.round_trip.is_some()).collect();
    let mut modes: Vec<Mode> = Vec::new();
    for v in &natural {
        if !modes.contains(&v.mode) {
            modes.push(v.mode);
        }
    }
    let panels: Vec<LogPanel> = modes
        .iter()
        .map(|mode| LogPanel {
            title: format!(
                "round trip, {}{}",
                mode.label(),
                if matches!(mode, Mode::Periodic { .. }) { " (CO-corrected)" } else { "" }
            ),
            x_label: "round trip (µs)".into(),
            y_label: "fraction of round trips above".into(),
            log_x: true,
            curves: natural
                .iter()
                .filter(|v| v.mode == *mode)
                .map(|v| Curve {
                    name: v.transport.name(),
                    points: v.round_trip.as_ref().map(|d| d.ccdf.clone()).unwrap_or_default(),
                    dots: false,
                })
                .collect(),
        })
        .collect();
    if !panels.is_empty() {
        let path = dir.join("transport_ccdf.png");
        save_log(&path, 1000, &panels)?;
        files.push(path);
    }
    let fastest = modes
        .iter()
        .filter_map(|m| match m {
            Mode::Periodic { rate_hz } => Some(*rate_hz),
            Mode::BackToBack => None,
        })
        .fold(None, |best: Option<f64>, r| Some(best.map_or(r, |b| b.max(r))));
    if let Some(rate) = fastest {
        let panels: Vec<LogPanel> = natural
            .iter()
            .filter(|v| v.mode == Mode::Periodic { rate_hz: rate })
            .map(|v| LogPanel {
                title: format!("{} at {rate} Hz: round trip of each ping", v.transport.name()),
                x_label: "time since the first measured ping (s)".into(),
                y_label: "round trip (µs)".into(),
                log_x: false,
                curves: vec![Curve {
                    name: v.transport.name(),
                    points: v.series.iter().map(|(t, rt)| (t * 1e-6, *rt)).collect(),
                    dots: true,
                }],
            })
            .collect();
        let path = dir.join("transport_timeline.png");
        save_log(&path, 1000, &panels)?;
        files.push(path);
    }
    let sizes: Vec<usize> = {
        let mut s: Vec<usize> = variants.iter().map(|v| v.payload_size).collect();
        s.sort_unstable();
        s.dedup();
        s
    };
    if sizes.len() > 1 {
        let mode = variants[0].mode;
        let mut curves = Vec::new();
        let mut names: Vec<String> = Vec::new();
        for v in variants {
            if !names.contains(&v.transport.name()) {
                names.push(v.transport.name());
            }
        }
        for name in &names {
            for (label, f) in [("p50", 0usize), ("p99.9", 1)] {
                let points = variants
                    .iter()
                    .filter(|v| v.transport.name() == *name && v.mode == mode)
                    .filter_map(|v| {
                        let d = v.round_trip.as_ref()?;
                        let y = if f == 0 { d.percentiles.p50_us } else { d.percentiles.p999_us };
                        Some((v.message_bytes.0 as f64, y))
                    })
                    .collect();
                curves.push(Curve { name: format!("{name} {label}"), points, dots: false });
            }
        }
        let path = dir.join("transport_sizes.png");
        save_log(
            &path,
            1000,
            &[LogPanel {
                title: format!("round trip against payload size, {}", mode.label()),
                x_label: "state message size (B)".into(),
                y_label: "round trip (µs)".into(),
                log_x: true,
                curves,
            }],
        )?;
        files.push(path);
    }
    Ok(files)
}

/// For each (load, rate) of `runs`, in their order, the run with the fewest deadline misses
/// (ties: the lower round-trip p50); runs that reported no misses come last.
pub fn best_per_load_and_rate(runs: &[LatencyVariant]) -> Vec<&LatencyVariant> {
    let key = |v: &LatencyVariant| {
        (v.deadline_misses.unwrap_or(u64::MAX), v.round_trip.as_ref().map_or(f64::INFINITY, |q| q.p50_us))
    };
    let mut best: Vec<&LatencyVariant> = Vec::new();
    for v in runs {
        match best.iter_mut().find(|b| b.load == v.load && b.rate_hz == v.rate_hz) {
            Some(b) => {
                let (mine, theirs) = (key(v), key(b));
                if mine.0 < theirs.0 || (mine.0 == theirs.0 && mine.1 < theirs.1) {
                    *b = v;
                }
            }
            None => best.push(v),
        }
    }
    best
}

/// CCDF points of the real runs (from the recorder's percentiles, per rate) and the plant's
/// period jitter over time at the highest rate.
pub fn latency_plots(dir: &Path, runs: &[LatencyVariant]) -> Result<Vec<PathBuf>, BenchError> {
    let mut files = Vec::new();
    let mut rates: Vec<f64> = Vec::new();
    for r in runs {
        if !rates.contains(&r.rate_hz) {
            rates.push(r.rate_hz);
        }
    }
    let panels: Vec<LogPanel> = rates
        .iter()
        .map(|rate| LogPanel {
            title: format!("xneck loop round trip at {rate} Hz, answered ticks (p50, p99, p99.9, max)"),
            x_label: "round trip (µs)".into(),
            y_label: "fraction of round trips above".into(),
            log_x: true,
            curves: runs
                .iter()
                .filter(|r| r.rate_hz == *rate)
                .filter_map(|r| {
                    let q = r.round_trip.as_ref()?;
                    let floor = 1.0 / q.samples.max(1) as f64;
                    Some(Curve {
                        name: r.label(),
                        points: vec![
                            (q.p50_us, 0.5),
                            (q.p99_us, 0.01),
                            (q.p999_us, 0.001),
                            (q.max_us, floor),
                        ],
                        dots: false,
                    })
                })
                .collect(),
        })
        .collect();
    if !panels.is_empty() {
        let path = dir.join("latency_ccdf.png");
        save_log(&path, 1000, &panels)?;
        files.push(path);
    }
    if let Some(top) = rates.iter().copied().reduce(f64::max) {
        let panels: Vec<xneck_record::plot::Panel> = runs
            .iter()
            .filter(|r| r.rate_hz == top && !r.jitter_series.is_empty())
            .map(|r| xneck_record::plot::Panel {
                title: format!("plant tick interval − period at {top} Hz, {}", r.label()),
                x_label: "time (s)".into(),
                y_label: "interval − period (µs)".into(),
                series: vec![xneck_record::plot::Series::new(r.label(), r.jitter_series.clone())],
            })
            .collect();
        if !panels.is_empty() {
            let path = dir.join("latency_jitter.png");
            xneck_record::plot::save_png(&path, 1000, &panels)
                .map_err(|e| BenchError::Report(e.to_string()))?;
            files.push(path);
        }
    }
    Ok(files)
}

/// Writes `bench.json`, `bench.md` (and the plots already listed in `report.files`) into `dir`.
pub fn write(dir: &Path, report: &BenchReport) -> Result<(), BenchError> {
    let json = serde_json::to_string_pretty(report).map_err(|e| BenchError::Report(e.to_string()))?;
    std::fs::write(dir.join("bench.json"), json).map_err(BenchError::io("writing bench.json"))?;
    std::fs::write(dir.join("bench.md"), markdown(report)).map_err(BenchError::io("writing bench.md"))?;
    Ok(())
}

/// The plant's late states beside the host's own timer lateness on its CPU, both counted both
/// ways (every late tick; one per stall).
fn late_states_table(s: &mut String, runs: &[LatencyVariant]) {
    let _ = writeln!(
        s,
        "\nLate states beside the host's timer: the plant's states published more than half a period \
         after their tick (ticks: every tick of a stall; stalls: each run of late ticks once), and a \
         timer thread with the plant's CPU, priority and rate sleeping to absolute deadlines for as \
         long right after the run (cyclictest's measure: ticks, every deadline it woke more than half \
         a period after; stalls, one per late wake-up). Ratio: the plant's over the timer's.\n"
    );
    let _ = writeln!(
        s,
        "| load | round | rate | strategy | plant late ticks | plant late stalls | timer late ticks | timer late stalls | ratio ticks / stalls | timer p50 | timer p99.9 | timer max |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for v in runs {
        let count = |n: Option<u64>| n.map_or("–".into(), |n| n.to_string());
        let timer = v.host_timer.as_ref();
        let ratio = |plant: Option<u64>, host: Option<u64>| match (plant, host) {
            (Some(p), Some(h)) if h > 0 => format!("{:.1}", p as f64 / h as f64),
            (Some(0), Some(0)) => "–".into(),
            (Some(_), Some(_)) => "∞".into(),
            _ => "–".into(),
        };
        let (ticks, stalls) = (v.late_states, v.late_stalls);
        let (timer_ticks, timer_stalls) = (timer.map(|t| t.late_ticks), timer.map(|t| t.late_stalls));
        let pct = |f: fn(&Percentiles) -> f64| {
            opt_us(timer.and_then(|t| t.lateness.as_ref()).map(|d| f(&d.percentiles)))
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} Hz | {} | {} | {} | {} | {} | {} / {} | {} | {} | {} |",
            v.load.name(),
            v.round + 1,
            v.rate_hz,
            v.strategy.name(),
            count(ticks),
            count(stalls),
            count(timer_ticks),
            count(timer_stalls),
            ratio(ticks, timer_ticks),
            ratio(stalls, timer_stalls),
            pct(|p| p.p50_us),
            pct(|p| p.p999_us),
            pct(|p| p.max_us),
        );
    }
}

/// `v`'s round trip p50 over the bare futex row's of the same mode and size, as `2.4×`.
fn over_futex(v: &VariantResult, rows: &[VariantResult]) -> String {
    let p50 = |r: &VariantResult| r.round_trip.as_ref().map(|d| d.percentiles.p50_us);
    let limit = rows
        .iter()
        .find(|r| {
            r.transport == Transport::Futex
                && r.mode == v.mode
                && r.payload_size == v.payload_size
                && r.layout == v.layout
        })
        .and_then(p50);
    match (p50(v), limit) {
        (Some(a), Some(b)) if b > 0.0 => format!("{:.2}×", a / b),
        _ => "–".into(),
    }
}

/// The round trip p50 of the natural-size row of `transport` in `mode` and `layout`, if it ran.
fn p50_of(rows: &[VariantResult], transport: Transport, mode: Mode, layout: &Layout) -> Option<f64> {
    rows.iter()
        .find(|r| r.transport == transport && r.mode == mode && r.payload_size == 0 && r.layout == *layout)
        .and_then(|r| r.round_trip.as_ref())
        .map(|d| d.percentiles.p50_us)
}

/// The targets against the limit, per natural-size iceoryx2 row: round trip p50 ≤ the Unix
/// socket's and ≤ 1.5× the bare futex row's in the same mode (where both ran).
pub fn limit_targets(rows: &[VariantResult]) -> Vec<TargetCheck> {
    rows.iter()
        .filter(|v| v.payload_size == 0 && matches!(v.transport, Transport::Iceoryx2(_)))
        .filter_map(|v| {
            let p50 = v.round_trip.as_ref()?.percentiles.p50_us;
            let futex = p50_of(rows, Transport::Futex, v.mode, &v.layout)?;
            let unix = p50_of(rows, Transport::Unix, v.mode, &v.layout);
            Some(TargetCheck {
                target: format!(
                    "{} {}: round trip p50 ≤ the Unix socket's and ≤ 1.5× the futex row's",
                    v.transport.name(),
                    v.mode.label()
                ),
                measured: format!(
                    "{} µs; unix {}; futex {} µs ({:.2}×)",
                    fmt_us(p50),
                    unix.map_or("not run".into(), |u| format!("{} µs", fmt_us(u))),
                    fmt_us(futex),
                    p50 / futex
                ),
                met: Some(p50 <= 1.5 * futex && unix.is_none_or(|u| p50 <= u)),
            })
        })
        .collect()
}

/// The loop's targets against the limit, per real run: its round trip p50 ≤ 2× the bare futex
/// row's at the same rate, and its late ticks ≤ 2× the host timer's after it.
pub fn loop_limit_targets(runs: &[LatencyVariant], bare: &[VariantResult]) -> Vec<TargetCheck> {
    let mut checks = Vec::new();
    for v in runs {
        let what =
            format!("{} Hz, {}, {}, round {}", v.rate_hz, v.strategy.name(), v.load.name(), v.round + 1);
        let futex = v.layout.and_then(|l| {
            p50_of(bare, Transport::Futex, Mode::Periodic { rate_hz: v.rate_hz }, &l.transport())
        });
        if let (Some(rt), Some(futex)) = (v.round_trip.as_ref(), futex) {
            checks.push(TargetCheck {
                target: format!("{what}: loop round trip p50 ≤ 2× the bare futex row's"),
                measured: format!(
                    "{} vs {} µs ({:.2}×)",
                    fmt_us(rt.p50_us),
                    fmt_us(futex),
                    rt.p50_us / futex
                ),
                met: Some(rt.p50_us <= 2.0 * futex),
            });
        }
        if let (Some(late), Some(timer)) = (v.late_states, v.host_timer.as_ref()) {
            checks.push(TargetCheck {
                target: format!("{what}: plant's late states ≤ 2× the host timer's (ticks; stalls)"),
                measured: format!(
                    "ticks {late} vs {}, stalls {} vs {} (of {} ticks)",
                    timer.late_ticks,
                    v.late_stalls.map_or("– (record incomplete)".into(), |n| n.to_string()),
                    timer.late_stalls,
                    v.states_published.map_or("–".into(), |n| n.to_string())
                ),
                met: Some(
                    late <= 2 * timer.late_ticks && v.late_stalls.is_none_or(|n| n <= 2 * timer.late_stalls),
                ),
            });
        }
    }
    checks
}

/// Every distinct layout the rows asked for, then per row what each side got.
fn transport_layout_table(s: &mut String, rows: &[VariantResult]) {
    let mut layouts: Vec<&Layout> = Vec::new();
    for v in rows {
        if !layouts.contains(&&v.layout) {
            layouts.push(&v.layout);
        }
    }
    let _ = writeln!(s, "\nReal-time layout of each row: what it asked for, then what each side got.\n");
    for l in layouts {
        let _ = writeln!(
            s,
            "- {}: ping side {}; echo side {}",
            l.name,
            super::layout::asked_text(&l.ping),
            super::layout::asked_text(&l.echo)
        );
    }
    let _ =
        writeln!(s, "\n| transport | mode | bytes | layout | ping side got | echo side got | gateways got |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for v in rows {
        let got = |g| if v.skipped.is_some() { "–".to_string() } else { granted_text(g) };
        let gateways: Vec<String> = v
            .gateways
            .iter()
            .map(|g| {
                format!(
                    "{} domain: streams {}; Zenoh {}",
                    g.ipc_domain.as_deref().unwrap_or("default"),
                    granted_text(&g.realtime),
                    granted_text(&g.zenoh_realtime)
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            v.transport.name(),
            v.mode.label(),
            v.message_bytes.0,
            v.layout.name,
            got(&v.ping_realtime),
            got(&v.echo.realtime),
            if gateways.is_empty() { "–".into() } else { gateways.join(" / ") },
        );
    }
}

/// Per real run the layout it asked for and what each process got.
fn latency_layout_table(s: &mut String, runs: &[LatencyVariant]) {
    let mut layouts: Vec<BenchLayout> = Vec::new();
    for l in runs.iter().filter_map(|v| v.layout) {
        if !layouts.contains(&l) {
            layouts.push(l);
        }
    }
    let _ = writeln!(
        s,
        "\nReal-time layout of each run: what it asked for, then what each process got (the recorder, a \
         thread of the launcher, runs on the normal scheduler).\n"
    );
    for l in layouts {
        let _ = writeln!(s, "- {}", l.text(true));
    }
    let _ = writeln!(s, "\n| load | round | rate | strategy | layout | got |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for v in runs {
        let got: Vec<String> = v
            .processes
            .iter()
            .map(|p| {
                format!("{}: {}", p.name, p.realtime.as_ref().map_or("not reported".into(), granted_text))
            })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} Hz | {} | {} | {} |",
            v.load.name(),
            v.round + 1,
            v.rate_hz,
            v.strategy.name(),
            v.layout.map_or("–", |l| l.kind.name()),
            got.join("; "),
        );
    }
}
