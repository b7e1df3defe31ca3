//! Which episodes of a dataset a policy is trained on.
//!
//! By default: every episode that succeeded, passed the validation gate (not quarantined) and is
//! an original recording (not produced by `corral dataset augment`), narrowed by `--filter
//! KEY=VALUE[,VALUE…]` arguments. Filters on different keys must all hold; the values of one
//! key (comma-separated, or the key repeated) are alternatives. Keys: `operator`,
//! `proficiency`, `task`, `embodiment`, `session`, `episode`.

use corral_dataset::{DatasetReader, EpisodeEntry};
use serde::{Deserialize, Serialize};

use crate::BcError;

/// The tags a filter can match.
pub const FILTER_KEYS: &[&str] = &[
    "operator",
    "proficiency",
    "task",
    "embodiment",
    "session",
    "episode",
];

/// One `KEY=VALUE[,VALUE…]` criterion.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TagFilter {
    /// One of [`FILTER_KEYS`].
    pub key: String,
    /// Accepted values.
    pub values: Vec<String>,
}

impl std::str::FromStr for TagFilter {
    type Err = BcError;
    fn from_str(s: &str) -> Result<Self, BcError> {
        let (key, values) = s.split_once('=').ok_or_else(|| {
            BcError::InvalidOption(format!(
                "filter {s:?}: expected KEY=VALUE[,VALUE…] with KEY one of {}",
                FILTER_KEYS.join(", ")
            ))
        })?;
        let key = key.trim();
        if !FILTER_KEYS.contains(&key) {
            return Err(BcError::InvalidOption(format!(
                "filter {s:?}: unknown key {key:?} (known: {})",
                FILTER_KEYS.join(", ")
            )));
        }
        let values: Vec<String> = values
            .split(',')
            .map(|v| v.trim().to_owned())
            .filter(|v| !v.is_empty())
            .collect();
        if values.is_empty() {
            return Err(BcError::InvalidOption(format!("filter {s:?}: no value")));
        }
        Ok(TagFilter {
            key: key.to_owned(),
            values,
        })
    }
}

impl std::fmt::Display for TagFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.key, self.values.join(","))
    }
}

/// What to train on (see the [module docs](self)).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Selection {
    /// Criteria; all must hold.
    pub filters: Vec<TagFilter>,
    /// Also train on episodes that did not succeed.
    pub include_failures: bool,
    /// Also train on quarantined episodes.
    pub include_quarantined: bool,
    /// Also train on episodes that `corral dataset augment` produced.
    pub include_augmented: bool,
}

/// What a selection kept and why the rest was left out.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SelectionReport {
    /// Episodes in the dataset.
    pub considered: usize,
    /// Left out by a filter.
    pub filtered_out: usize,
    /// Left out as unsuccessful.
    pub unsuccessful: usize,
    /// Left out as quarantined.
    pub quarantined: usize,
    /// Left out as augmented copies.
    pub augmented: usize,
    /// Kept, in commit order.
    pub selected: Vec<String>,
}

impl Selection {
    /// Whether the entry passes every filter (ignoring success, quarantine and provenance).
    pub fn matches_filters(&self, entry: &EpisodeEntry<'_>) -> bool {
        let m = entry.meta;
        // Filters on the same key are alternatives, like comma-separated values.
        FILTER_KEYS.iter().all(|&key| {
            let mut of_key = self.filters.iter().filter(|f| f.key == key).peekable();
            if of_key.peek().is_none() {
                return true;
            }
            let value = match key {
                "operator" => &m.operator_id,
                "proficiency" => &m.proficiency,
                "task" => &m.task_id,
                "embodiment" => &m.embodiment,
                "session" => &m.session_id,
                _ => &m.episode_id,
            };
            of_key.any(|f| f.values.iter().any(|v| v == value))
        })
    }

    /// The episodes of `reader` to train on.
    pub fn select(&self, reader: &DatasetReader) -> SelectionReport {
        let entries = reader.entries();
        let mut report = SelectionReport {
            considered: entries.len(),
            ..SelectionReport::default()
        };
        for entry in &entries {
            if !self.matches_filters(entry) {
                report.filtered_out += 1;
            } else if !self.include_augmented && corral_dataset::augment::is_augmented(entry) {
                report.augmented += 1;
            } else if !self.include_quarantined && entry.validation.is_quarantined() {
                report.quarantined += 1;
            } else if !self.include_failures && !entry.meta.success {
                report.unsuccessful += 1;
            } else {
                report.selected.push(entry.meta.episode_id.clone());
            }
        }
        report
    }
}

impl std::fmt::Display for SelectionReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} episodes selected ({} filtered out, {} unsuccessful, {} quarantined, {} \
             augmented left out)",
            self.selected.len(),
            self.considered,
            self.filtered_out,
            self.unsuccessful,
            self.quarantined,
            self.augmented
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_parse_and_refuse_clearly() {
        let f: TagFilter = "operator=op1, op2".parse().unwrap();
        assert_eq!(f.key, "operator");
        assert_eq!(f.values, vec!["op1", "op2"]);
        assert_eq!(f.to_string(), "operator=op1,op2");
        let err = "colour=red".parse::<TagFilter>().unwrap_err().to_string();
        assert!(err.contains("unknown key \"colour\""), "{err}");
        let err = "operator".parse::<TagFilter>().unwrap_err().to_string();
        assert!(err.contains("KEY=VALUE"), "{err}");
        let err = "operator=".parse::<TagFilter>().unwrap_err().to_string();
        assert!(err.contains("no value"), "{err}");
    }
}
