//! `corral dataset filter`: a new dataset with the episodes of another that match every given
//! criterion (operator, embodiment, task, success, start time, validation verdict).
//!
//! Selection reads only the episodes' metadata records; the selected episodes are copied with
//! their ids, validation verdicts, statistics and source tags.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::DatasetError;
use crate::merge::{Progress, copy_episode, prepare_output};
use crate::reader::{DatasetReader, EpisodeEntry};
use crate::writer::{DatasetWriter, WriterOptions};

/// Which validation verdict to keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ValidationFilter {
    /// Episodes that passed the gate.
    Passed,
    /// Episodes kept in quarantine.
    Quarantined,
}

/// Selection criteria; an empty list or `None` does not constrain. Lists match any of their
/// values.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Filter {
    /// Operator ids.
    pub operators: Vec<String>,
    /// Embodiments (robots).
    pub embodiments: Vec<String>,
    /// Task ids.
    pub tasks: Vec<String>,
    /// The `success` tag.
    pub success: Option<bool>,
    /// Episodes that started at or after this time, ns since the Unix epoch (`started_at_ns`).
    pub since_ns: Option<u64>,
    /// Episodes that started before this time, ns since the Unix epoch.
    pub until_ns: Option<u64>,
    /// The validation verdict.
    pub validation: Option<ValidationFilter>,
}

impl Filter {
    /// Whether the episode matches every criterion.
    pub fn matches(&self, entry: &EpisodeEntry<'_>) -> bool {
        let m = entry.meta;
        let any = |list: &[String], v: &str| list.is_empty() || list.iter().any(|x| x == v);
        any(&self.operators, &m.operator_id)
            && any(&self.embodiments, &m.embodiment)
            && any(&self.tasks, &m.task_id)
            && self.success.is_none_or(|s| s == m.success)
            && self.since_ns.is_none_or(|t| m.started_at_ns >= t)
            && self.until_ns.is_none_or(|t| m.started_at_ns < t)
            && self.validation.is_none_or(|v| {
                (v == ValidationFilter::Quarantined) == entry.validation.is_quarantined()
            })
    }
}

/// What a filter run did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FilterSummary {
    /// Output dataset.
    pub output: PathBuf,
    /// Episodes in the input.
    pub considered: u64,
    /// Episodes copied.
    pub selected: Vec<String>,
    /// Size of the output, bytes.
    pub bytes: u64,
}

/// Copies the episodes of `input` that match `filter` into the new dataset `output` (which must
/// not exist or be empty).
pub fn filter_dataset(
    input: &Path,
    output: &Path,
    filter: &Filter,
    options: WriterOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<FilterSummary, DatasetError> {
    let reader = DatasetReader::open(input)?;
    let entries = reader.entries();
    let chosen: Vec<(String, u64)> = entries
        .iter()
        .filter(|e| filter.matches(e))
        .map(|e| (e.meta.episode_id.clone(), e.data_bytes))
        .collect();
    prepare_output(output)?;
    let mut writer = DatasetWriter::create_or_open(output, options)?;
    let total = chosen.iter().map(|(_, b)| b).sum();
    let mut done = 0;
    progress(Progress { done, total });
    for (id, bytes) in &chosen {
        copy_episode(&reader, id, &mut writer, None)?;
        done += bytes;
        progress(Progress { done, total });
    }
    let summary = writer.finish()?;
    Ok(FilterSummary {
        output: output.to_owned(),
        considered: entries.len() as u64,
        selected: chosen.into_iter().map(|(id, _)| id).collect(),
        bytes: summary.bytes,
    })
}

/// Parses a time for `--since` / `--until`: nanoseconds since the Unix epoch (digits only), or a
/// UTC date-time `YYYY-MM-DD`, `YYYY-MM-DDTHH:MM[:SS[.fraction]]` with an optional `Z`. The error
/// says what is accepted.
pub fn parse_time(s: &str) -> Result<u64, String> {
    let bad = || {
        format!(
            "bad time {s:?}: expected nanoseconds since the Unix epoch or a UTC date-time like \
             2026-12-14 or 2026-12-14T19:30:00Z"
        )
    };
    let s = s.trim();
    if !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) {
        return s.parse().map_err(|_| bad());
    }
    let s = s.strip_suffix('Z').unwrap_or(s);
    let (date, time) = match s.split_once(['T', ' ']) {
        Some((d, t)) => (d, Some(t)),
        None => (s, None),
    };
    let num = |v: &str, lo: u64, hi: u64| -> Result<u64, String> {
        if v.is_empty() || !v.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        let n: u64 = v.parse().map_err(|_| bad())?;
        if (lo..=hi).contains(&n) {
            Ok(n)
        } else {
            Err(bad())
        }
    };
    let mut parts = date.split('-');
    let (Some(y), Some(mo), Some(d), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(bad());
    };
    let (y, mo, d) = (num(y, 1970, 9999)?, num(mo, 1, 12)?, num(d, 1, 31)?);
    let mut secs = days_from_civil(y, mo, d) * 86_400;
    let mut nanos = 0;
    if let Some(time) = time {
        let mut parts = time.split(':');
        let (Some(h), Some(mi)) = (parts.next(), parts.next()) else {
            return Err(bad());
        };
        secs += num(h, 0, 23)? * 3600 + num(mi, 0, 59)? * 60;
        if let Some(sec) = parts.next() {
            let (whole, frac) = sec.split_once('.').unwrap_or((sec, ""));
            secs += num(whole, 0, 60)?;
            if !frac.is_empty() {
                if frac.len() > 9 {
                    return Err(bad());
                }
                nanos = num(frac, 0, 999_999_999)? * 10u64.pow(9 - frac.len() as u32);
            }
        }
        if parts.next().is_some() {
            return Err(bad());
        }
    }
    secs.checked_mul(1_000_000_000)
        .and_then(|ns| ns.checked_add(nanos))
        .ok_or_else(bad)
}

/// Days from 1970-01-01 to the given proleptic Gregorian date (Howard Hinnant's algorithm),
/// for years from 1970.
fn days_from_civil(y: u64, m: u64, d: u64) -> u64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y / 400;
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_parse_as_utc() {
        assert_eq!(parse_time("0"), Ok(0));
        assert_eq!(parse_time("1970-01-02"), Ok(86_400_000_000_000));
        assert_eq!(
            parse_time("2026-12-14T19:30:00Z"),
            Ok(1_797_276_600_000_000_000)
        );
        assert_eq!(
            parse_time("2000-03-01T00:00:00.5"),
            Ok(951_868_800_500_000_000)
        );
        for bad in [
            "",
            "yesterday",
            "2026-13-01",
            "2026-12-14T25:00",
            "2026-12-14T1:2:3:4",
        ] {
            assert!(parse_time(bad).unwrap_err().contains("bad time"), "{bad}");
        }
    }
}
