//! [`DatasetInfo`]: the counts `corral dataset info` prints.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use corral_wire::record::EpisodeMeta;

use crate::writer::Validation;

/// Summary counts of a dataset, from its episode metadata records (no message is decoded).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DatasetInfo {
    /// Dataset directory or shard file.
    pub path: PathBuf,
    /// Number of episodes.
    pub episodes: u64,
    /// Number of steps over all episodes (sum of the `length` tags).
    pub steps: u64,
    /// Episodes whose `success` tag is true.
    pub successes: u64,
    /// Episodes that passed the validation gate.
    pub passed: u64,
    /// Episodes kept in quarantine.
    pub quarantined: u64,
    /// Quarantined episodes per defect code (the part of a reason before `:`); an episode with
    /// several defects counts under each.
    pub quarantine_reasons: BTreeMap<String, u64>,
    /// Episodes per operator id.
    pub operators: BTreeMap<String, u64>,
    /// Episodes per robot (embodiment).
    pub robots: BTreeMap<String, u64>,
    /// Episodes per task id.
    pub tasks: BTreeMap<String, u64>,
    /// Size of the shard files plus the manifest, bytes.
    pub bytes_on_disk: u64,
    /// Every shard, in order.
    pub shards: Vec<ShardInfo>,
    /// The current gate's verdicts, when it was re-run ([`DatasetInfo::set_current`]); the
    /// counts above are the verdicts stored at commit.
    pub current: Option<CurrentVerdicts>,
}

/// What the current gate says of the dataset's episodes.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CurrentVerdicts {
    /// The gate's version ([`crate::verdicts::GATE_VERSION`]).
    pub gate_version: u32,
    /// Episodes it passes.
    pub passed: u64,
    /// Episodes it fails.
    pub failed: u64,
    /// Failing episodes per defect code.
    pub failing_checks: BTreeMap<String, u64>,
    /// Episodes whose stored verdict differs from the current one.
    pub judged_differently: u64,
    /// Episodes that could not be read, so not judged.
    pub unreadable: u64,
}

impl CurrentVerdicts {
    /// `current gate v3: 40 passed, 2 failed, 1 unreadable`: the one line `info` and `stats`
    /// both print.
    pub fn headline(&self) -> String {
        let mut line = format!(
            "current gate v{}: {} passed, {} failed",
            self.gate_version, self.passed, self.failed
        );
        if self.unreadable > 0 {
            line.push_str(&format!(", {} unreadable", self.unreadable));
        }
        line
    }
}

/// One shard file.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ShardInfo {
    /// File.
    pub path: PathBuf,
    /// Has its summary and footer; `false` while being written or after its writer died.
    pub finished: bool,
    /// Episodes in it.
    pub episodes: u64,
    /// Steps in it.
    pub steps: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// Bytes after its last complete episode that readers ignore (unfinished shards only).
    pub torn_tail_bytes: u64,
}

impl DatasetInfo {
    pub(crate) fn from_episodes(
        path: PathBuf,
        episodes: &[EpisodeMeta],
        validations: &[Validation],
        bytes_on_disk: u64,
        shards: Vec<ShardInfo>,
    ) -> Self {
        let mut info = DatasetInfo {
            path,
            episodes: episodes.len() as u64,
            steps: 0,
            successes: 0,
            passed: 0,
            quarantined: 0,
            quarantine_reasons: BTreeMap::new(),
            operators: BTreeMap::new(),
            robots: BTreeMap::new(),
            tasks: BTreeMap::new(),
            bytes_on_disk,
            shards,
            current: None,
        };
        for e in episodes {
            info.steps += u64::from(e.length);
            info.successes += u64::from(e.success);
            *info.operators.entry(e.operator_id.clone()).or_default() += 1;
            *info.robots.entry(e.embodiment.clone()).or_default() += 1;
            *info.tasks.entry(e.task_id.clone()).or_default() += 1;
        }
        for v in validations {
            match v {
                Validation::Passed => info.passed += 1,
                Validation::Quarantined(reasons) => {
                    info.quarantined += 1;
                    for code in crate::validate::defect_codes(reasons) {
                        *info.quarantine_reasons.entry(code.to_owned()).or_default() += 1;
                    }
                }
            }
        }
        info
    }

    /// Adds the current gate's verdicts (from [`crate::verdicts::judge_dataset`]).
    pub fn set_current(&mut self, verdicts: &crate::verdicts::DatasetVerdicts) {
        let counts = verdicts.current();
        self.current = Some(CurrentVerdicts {
            gate_version: verdicts.gate_version,
            passed: counts.passed,
            failed: counts.failed,
            failing_checks: counts.by_code,
            judged_differently: verdicts.disagreeing().count() as u64,
            unreadable: verdicts.unreadable.len() as u64,
        });
    }

    /// Fraction of episodes that succeeded, in `[0, 1]`; `None` for an empty dataset.
    pub fn success_rate(&self) -> Option<f64> {
        // Episode counts are far below 2^53; the conversion is exact.
        #[allow(clippy::cast_precision_loss)]
        (self.episodes > 0).then(|| self.successes as f64 / self.episodes as f64)
    }
}

/// `1.5 GiB`, `12.0 KiB`, `512 B`.
fn human_bytes(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["KiB", "MiB", "GiB", "TiB", "PiB"];
    if bytes < 1024 {
        return format!("{bytes} B");
    }
    // Display only; rounding is intended.
    #[allow(clippy::cast_precision_loss)]
    let mut value = bytes as f64 / 1024.0;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", UNITS[unit])
}

fn table(f: &mut fmt::Formatter<'_>, heading: &str, rows: &BTreeMap<String, u64>) -> fmt::Result {
    let width = rows
        .keys()
        .map(|k| k.chars().count())
        .chain([heading.chars().count()])
        .max()
        .unwrap_or(0);
    writeln!(f)?;
    writeln!(f, "  {heading:<width$}  episodes")?;
    for (name, count) in rows {
        writeln!(f, "  {name:<width$}  {count:>8}")?;
    }
    Ok(())
}

impl fmt::Display for DatasetInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "dataset        {}", self.path.display())?;
        writeln!(f, "episodes       {}", self.episodes)?;
        writeln!(f, "steps          {}", self.steps)?;
        match self.success_rate() {
            Some(rate) => writeln!(
                f,
                "success rate   {:.1} % ({} of {})",
                rate * 100.0,
                self.successes,
                self.episodes
            )?,
            None => writeln!(f, "success rate   -")?,
        }
        match &self.current {
            None => writeln!(
                f,
                "validation     {} passed, {} quarantined (stored at commit, not re-checked)",
                self.passed, self.quarantined
            )?,
            Some(c) if c.judged_differently == 0 && c.unreadable == 0 => writeln!(
                f,
                "validation     {} passed, {} quarantined (stored and current gate v{} agree)",
                self.passed, self.quarantined, c.gate_version
            )?,
            Some(c) => {
                writeln!(f, "validation     {}", c.headline())?;
                writeln!(
                    f,
                    "               stored at commit: {} passed, {} quarantined ({} judged \
                     differently now)",
                    self.passed, self.quarantined, c.judged_differently
                )?;
            }
        }
        let unfinished = self.shards.iter().filter(|s| !s.finished).count();
        write!(
            f,
            "size on disk   {} in {} shard{}",
            human_bytes(self.bytes_on_disk),
            self.shards.len(),
            if self.shards.len() == 1 { "" } else { "s" }
        )?;
        if unfinished > 0 {
            write!(f, " ({unfinished} unfinished, read linearly)")?;
        }
        writeln!(f)?;
        table(f, "operator", &self.operators)?;
        table(f, "robot", &self.robots)?;
        table(f, "task", &self.tasks)?;
        if !self.quarantine_reasons.is_empty() {
            table(f, "quarantine reason (stored)", &self.quarantine_reasons)?;
        }
        if let Some(c) = &self.current
            && !c.failing_checks.is_empty()
        {
            table(f, "failing check (current gate)", &c.failing_checks)?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "  shard                   episodes     steps        size  state"
        )?;
        for s in &self.shards {
            let name = s.path.file_name().map_or_else(
                || s.path.display().to_string(),
                |n| n.to_string_lossy().into(),
            );
            let state = if s.finished {
                "finished".to_owned()
            } else if s.torn_tail_bytes > 0 {
                format!(
                    "unfinished, {} torn tail ignored",
                    human_bytes(s.torn_tail_bytes)
                )
            } else {
                "unfinished".to_owned()
            };
            writeln!(
                f,
                "  {name:<22}  {:>8}  {:>8}  {:>10}  {state}",
                s.episodes,
                s.steps,
                human_bytes(s.bytes)
            )?;
        }
        Ok(())
    }
}
