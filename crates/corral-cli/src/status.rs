//! `corral status`: asks the coordinator for its [`Status`] and prints it as tables (operators,
//! plan progress per task and embodiment, workers and load) or, with `--json`, as the JSON the
//! dashboard serves at `/status.json`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use corral_bus::{Bus, BusConfig, keys};
use corral_dataset::audit::{AuditOptions, audit_dir};
use corral_wire::Message;
use corral_wire::coordinator_to_client::Status;

use crate::config::{self, FileConfig};
use crate::role_args::{ArchiverArgs, BusArgs, StatusArgs};

/// Queries the coordinator once and prints what it answers on stdout.
pub async fn run(args: StatusArgs, file: &FileConfig) -> anyhow::Result<()> {
    let bus_config = client_bus(&args.bus, file)?;
    let wait = Duration::from_secs(args.timeout_s.max(1));
    // One deadline for joining the bus and the answer. A role's bus retries an unreachable
    // router forever, and Zenoh's open then blocks the thread that polls it, so a timeout
    // around it never fires. The fetch runs on a thread and runtime of its own instead; if it
    // is still stuck at the deadline, the command fails and process exit ends that thread.
    let (tx, rx) = tokio::sync::oneshot::channel();
    let for_thread = bus_config.clone();
    std::thread::Builder::new()
        .name("corral-status".into())
        .spawn(move || {
            let result = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .build()
                .context("while starting the status runtime")
                .and_then(|rt| rt.block_on(fetch(&for_thread, wait)));
            // The receiver is gone only if the command already gave up.
            let _ = tx.send(result);
        })
        .context("while starting the status thread")?;
    let status = match tokio::time::timeout(wait, rx).await {
        Ok(Ok(result)) => result?,
        Ok(Err(_)) => bail!("the status thread stopped without an answer"),
        Err(_) => bail!(
            "no status from the coordinator within {} s (is the router reachable at {}, and the coordinator running?)",
            wait.as_secs(),
            bus_config.connect.join(", ")
        ),
    };
    let quality = match &args.dataset {
        Some(dir) => Some(operator_quality(dir, file)?),
        None => None,
    };
    if args.json {
        let mut value =
            serde_json::to_value(&status).context("while encoding the status as JSON")?;
        if let (Some(q), Some(map)) = (&quality, value.as_object_mut()) {
            map.insert(
                "operator_quality".to_owned(),
                serde_json::to_value(q).context("while encoding the operator quality")?,
            );
        }
        let json =
            serde_json::to_string_pretty(&value).context("while encoding the status as JSON")?;
        println!("{json}");
    } else {
        print!("{}", render(&status));
        if let Some(q) = &quality {
            print!("{}", render_quality(q));
        }
    }
    Ok(())
}

/// What `--dataset` adds: each operator's quality as the audit judges the dataset.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OperatorQuality {
    /// Dataset directory judged.
    pub dataset: PathBuf,
    /// Per operator, in the audit's order.
    pub operators: Vec<OperatorQualityRow>,
}

/// One operator's quality.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OperatorQualityRow {
    /// Operator id.
    pub operator_id: String,
    /// Episodes in the dataset.
    pub episodes: u64,
    /// Success rate.
    pub success_rate: Option<f64>,
    /// The audit's quality score, 0–100 (`None`: never shared a task with another operator).
    pub quality_score: Option<f64>,
    /// The audit's flags on this operator, each with its reason.
    pub flags: Vec<String>,
}

/// Audits `dir` (the gate thresholds of the config file) and keeps each operator's score.
fn operator_quality(dir: &Path, file: &FileConfig) -> anyhow::Result<OperatorQuality> {
    let options = AuditOptions {
        gate: crate::config::gate_config(file)?,
        ..AuditOptions::default()
    };
    let report = audit_dir(dir, &options, None, |_, _| {})
        .with_context(|| format!("while auditing {}", dir.display()))?;
    let operators = report
        .operators
        .iter()
        .map(|o| OperatorQualityRow {
            operator_id: o.operator_id.clone(),
            episodes: o.episodes,
            success_rate: o.success_rate,
            quality_score: o.quality_score,
            flags: report
                .operator_flags
                .iter()
                .filter(|f| f.operator == o.operator_id)
                .map(|f| f.reason.clone())
                .collect(),
        })
        .collect();
    Ok(OperatorQuality {
        dataset: dir.to_owned(),
        operators,
    })
}

/// The quality table, under its heading.
pub fn render_quality(q: &OperatorQuality) -> String {
    let mut out = format!("\nOPERATOR QUALITY (dataset {})\n", q.dataset.display());
    let mut t = Table::new(&[
        ("operator", Align::Left),
        ("episodes", Align::Right),
        ("success", Align::Right),
        ("quality", Align::Right),
        ("flags", Align::Left),
    ]);
    for o in &q.operators {
        t.row(vec![
            o.operator_id.clone(),
            o.episodes.to_string(),
            o.success_rate
                .map_or_else(|| DASH.into(), |r| format!("{:.0} %", 100.0 * r)),
            o.quality_score
                .map_or_else(|| DASH.into(), |s| format!("{s:.0}")),
            if o.flags.is_empty() {
                DASH.into()
            } else {
                o.flags.len().to_string()
            },
        ]);
    }
    t.write(&mut out);
    for o in &q.operators {
        for f in &o.flags {
            let _ = writeln!(
                out,
                "  FLAG {}: {}",
                printable(&o.operator_id),
                printable(f)
            );
        }
    }
    out.push_str(
        "  quality: the audit's 0–100 score (50 = on par with the other operators of the same tasks; \
         `corral dataset audit` shows its parts)\n",
    );
    out
}

async fn fetch(bus_config: &BusConfig, wait: Duration) -> anyhow::Result<Status> {
    let bus = Bus::open(bus_config)
        .await
        .context("while joining the bus")?;
    let reply = bus
        .query(keys::COORDINATOR_STATUS, &Message::StatusRequest, wait)
        .await;
    bus.close().await;
    match reply.context("while asking the coordinator for its status")? {
        Message::Status(status) => Ok(*status),
        other => bail!(
            "the coordinator answered the status request with {} instead of Status",
            other.kind()
        ),
    }
}

/// The bus of a plain client: flags, then the file's `[bus]`, then a client of the default
/// router. `config.rs` keeps that resolution private to its role constructors; the archiver's is
/// exactly a client's (the archiver-only fields are ignored), so this borrows it rather than
/// copying the precedence rules. If `config.rs` grows a public `client_bus`, use that instead.
fn client_bus(bus: &BusArgs, file: &FileConfig) -> anyhow::Result<BusConfig> {
    let as_archiver = ArchiverArgs {
        bus: bus.clone(),
        out: None,
        key: None,
        print_key: false,
        coordinator_key: None,
    };
    Ok(config::archiver(&as_archiver, file)?.bus)
}

/// The three tables, each under a heading, ending with a newline.
pub fn render(status: &Status) -> String {
    let mut out = String::new();
    let met = status
        .plan
        .iter()
        .filter(|p| p.successes >= p.target)
        .count();
    let _ = writeln!(
        out,
        "plan {}: {met} of {} lines met",
        if status.plan_complete {
            "complete"
        } else {
            "in progress"
        },
        status.plan.len()
    );

    out.push_str("\nOPERATORS\n");
    let mut t = Table::new(&[
        ("operator", Align::Left),
        ("proficiency", Align::Left),
        ("state", Align::Left),
        ("session", Align::Left),
        ("session left", Align::Right),
        ("break left", Align::Right),
        ("today", Align::Right),
        ("episodes", Align::Right),
    ]);
    for o in &status.operators {
        t.row(vec![
            o.operator_id.clone(),
            o.proficiency.clone(),
            o.state.clone(),
            o.session_id.clone().unwrap_or_else(|| DASH.into()),
            duration(o.session_left_s),
            duration(o.break_left_s),
            duration(Some(o.today_s)),
            o.committed.to_string(),
        ]);
    }
    t.write(&mut out);

    out.push_str("\nPLAN\n");
    let mut t = Table::new(&[
        ("task", Align::Left),
        ("embodiment", Align::Left),
        ("successes / target", Align::Left),
        ("committed", Align::Right),
        ("operators / min", Align::Right),
        ("top share", Align::Right),
    ]);
    for p in &status.plan {
        t.row(vec![
            p.task_id.clone(),
            p.embodiment.clone(),
            progress(p.successes, p.target),
            p.committed.to_string(),
            format!("{} / {}", p.operators, p.min_operators),
            percent(p.top_share),
        ]);
    }
    t.write(&mut out);

    out.push_str("\nWORKERS\n");
    let mut t = Table::new(&[
        ("worker", Align::Left),
        ("sessions / capacity", Align::Left),
    ]);
    for w in &status.workers {
        t.row(vec![w.worker_id.clone(), progress(w.sessions, w.capacity)]);
    }
    t.write(&mut out);
    out
}

const DASH: &str = "-";
const BAR_WIDTH: usize = 20;

/// `[#####---------------] 3 / 12`: a bar of `done / total`, full once `done >= total`.
fn progress(done: u32, total: u32) -> String {
    let filled = if total == 0 {
        0
    } else {
        // Rounded down, so a bar is full only when the line is met.
        (u64::from(done.min(total)) * BAR_WIDTH as u64 / u64::from(total)) as usize
    };
    format!(
        "[{}{}] {done} / {total}",
        "#".repeat(filled),
        "-".repeat(BAR_WIDTH - filled)
    )
}

/// Seconds as `m:ss` or `h:mm:ss`, the way the dashboard shows them; `-` when absent.
fn duration(seconds: Option<f64>) -> String {
    let Some(s) = seconds.filter(|s| s.is_finite()) else {
        return DASH.into();
    };
    // Clamped and rounded first, so the cast cannot truncate a negative or huge value.
    let s = s.max(0.0).round().min(u64::MAX as f64) as u64;
    let (h, m, s) = (s / 3600, s % 3600 / 60, s % 60);
    if h > 0 {
        format!("{h}:{m:02}:{s:02}")
    } else {
        format!("{m}:{s:02}")
    }
}

fn percent(share: f64) -> String {
    if share.is_finite() {
        format!("{:.0}%", share * 100.0)
    } else {
        DASH.into()
    }
}

#[derive(Debug, Clone, Copy)]
enum Align {
    Left,
    Right,
}

/// A text table: columns padded to their widest cell, two spaces apart.
#[derive(Debug)]
struct Table {
    columns: Vec<(String, Align)>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn new(columns: &[(&str, Align)]) -> Table {
        Table {
            columns: columns
                .iter()
                .map(|(name, align)| (name.to_uppercase(), *align))
                .collect(),
            rows: Vec::new(),
        }
    }

    fn row(&mut self, cells: Vec<String>) {
        // Labels come from config files and the network: keep control characters (escape
        // sequences, newlines) out of the terminal.
        self.rows.push(cells.iter().map(|c| printable(c)).collect());
    }

    fn write(&self, out: &mut String) {
        if self.rows.is_empty() {
            out.push_str("  (none)\n");
            return;
        }
        let widths: Vec<usize> = self
            .columns
            .iter()
            .enumerate()
            .map(|(i, (name, _))| {
                self.rows
                    .iter()
                    .filter_map(|r| r.get(i))
                    .map(|c| c.chars().count())
                    .chain([name.chars().count()])
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        let header: Vec<String> = self.columns.iter().map(|(n, _)| n.clone()).collect();
        for cells in std::iter::once(&header).chain(&self.rows) {
            let mut line = String::from(" ");
            for (i, ((_, align), width)) in self.columns.iter().zip(&widths).enumerate() {
                let cell = cells.get(i).map(String::as_str).unwrap_or("");
                let _ = match align {
                    Align::Left => write!(line, " {cell:<width$} "),
                    Align::Right => write!(line, " {cell:>width$} "),
                };
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
    }
}

fn printable(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_control() { '?' } else { c })
        .collect()
}

#[cfg(test)]
mod tests {
    use corral_wire::coordinator_to_client::{OperatorStatus, PlanRowStatus, WorkerStatus};

    use super::*;

    #[test]
    fn the_quality_table_shows_scores_flags_and_dashes() {
        let q = OperatorQuality {
            dataset: PathBuf::from("data"),
            operators: vec![
                OperatorQualityRow {
                    operator_id: "alice".into(),
                    episodes: 12,
                    success_rate: Some(0.75),
                    quality_score: Some(61.4),
                    flags: Vec::new(),
                },
                OperatorQualityRow {
                    operator_id: "bob\x1b[31m".into(),
                    episodes: 3,
                    success_rate: None,
                    quality_score: None,
                    flags: vec!["relative_jerk 0.6 is 3.1× the others' 0.2".into()],
                },
            ],
        };
        let text = render_quality(&q);
        assert!(text.contains("OPERATOR QUALITY (dataset data)"), "{text}");
        let alice = text.lines().find(|l| l.contains("alice")).unwrap();
        assert!(alice.contains("75 %") && alice.contains("61"), "{alice}");
        let bob = text
            .lines()
            .find(|l| l.trim_start().starts_with("bob"))
            .unwrap();
        assert!(bob.contains('1') && bob.contains(DASH), "{bob}");
        assert!(text.contains("FLAG bob"), "{text}");
        assert!(text.contains("3.1× the others'"), "{text}");
        // No escape sequence from an operator id reaches the terminal.
        assert!(!text.contains('\x1b'), "{text:?}");
    }

    fn status() -> Status {
        Status {
            at_ns: 1_700_000_000_000_000_000,
            operators: vec![
                OperatorStatus {
                    operator_id: "alice".into(),
                    proficiency: "better".into(),
                    state: "in_session".into(),
                    session_id: Some("s-0001".into()),
                    session_left_s: Some(1500.4),
                    break_left_s: None,
                    today_s: 3725.0,
                    committed: 12,
                },
                OperatorStatus {
                    operator_id: "bob".into(),
                    proficiency: "okay\x1b[31m".into(),
                    state: "on_break".into(),
                    session_id: None,
                    session_left_s: None,
                    break_left_s: Some(59.6),
                    today_s: 1800.0,
                    committed: 3,
                },
            ],
            plan: vec![
                PlanRowStatus {
                    task_id: "pendulum-swingup".into(),
                    embodiment: "pendulum".into(),
                    target: 10,
                    successes: 3,
                    committed: 4,
                    operators: 2,
                    min_operators: 3,
                    top_share: 2.0 / 3.0,
                },
                PlanRowStatus {
                    task_id: "reach".into(),
                    embodiment: "arm2".into(),
                    target: 4,
                    successes: 4,
                    committed: 4,
                    operators: 2,
                    min_operators: 2,
                    top_share: 0.5,
                },
            ],
            workers: vec![WorkerStatus {
                worker_id: "w1".into(),
                capacity: 4,
                sessions: 1,
            }],
            plan_complete: false,
        }
    }

    #[test]
    fn the_tables_show_every_operator_plan_line_and_worker() {
        let text = render(&status());
        let expected = "\
plan in progress: 1 of 2 lines met

OPERATORS
  OPERATOR  PROFICIENCY  STATE       SESSION  SESSION LEFT  BREAK LEFT    TODAY  EPISODES
  alice     better       in_session  s-0001          25:00           -  1:02:05        12
  bob       okay?[31m    on_break    -                   -        1:00    30:00         3

PLAN
  TASK              EMBODIMENT  SUCCESSES / TARGET             COMMITTED  OPERATORS / MIN  TOP SHARE
  pendulum-swingup  pendulum    [######--------------] 3 / 10          4            2 / 3        67%
  reach             arm2        [####################] 4 / 4           4            2 / 2        50%

WORKERS
  WORKER  SESSIONS / CAPACITY
  w1      [#####---------------] 1 / 4
";
        assert_eq!(text, expected, "\n{text}");
    }

    #[test]
    fn empty_tables_say_none_and_a_met_plan_says_complete() {
        let status = Status {
            at_ns: 0,
            operators: vec![],
            plan: vec![],
            workers: vec![],
            plan_complete: true,
        };
        assert_eq!(
            render(&status),
            "plan complete: 0 of 0 lines met\n\nOPERATORS\n  (none)\n\nPLAN\n  (none)\n\nWORKERS\n  (none)\n"
        );
    }

    #[test]
    fn durations_bars_and_shares_format_like_the_dashboard() {
        assert_eq!(duration(None), "-");
        assert_eq!(duration(Some(f64::NAN)), "-");
        assert_eq!(duration(Some(-5.0)), "0:00");
        assert_eq!(duration(Some(59.4)), "0:59");
        assert_eq!(duration(Some(3600.0)), "1:00:00");
        assert_eq!(progress(0, 0), "[--------------------] 0 / 0");
        assert_eq!(progress(19, 20), "[###################-] 19 / 20");
        assert_eq!(progress(30, 20), "[####################] 30 / 20");
        assert_eq!(percent(0.4), "40%");
        assert_eq!(percent(f64::INFINITY), "-");
    }
}
