//! The comparison's output: Markdown tables, one sentence per finding, a self-contained HTML
//! page with an SVG bar chart, and JSON.

use std::fmt::Write as _;
use std::path::Path;

use super::{CompareReport, CompareRow, OperatorRow};
use crate::BcError;

/// A policy's cells: label, episodes, steps, train loss, success rate, 95 % interval.
fn policy_cells(r: &CompareRow) -> [String; 6] {
    [
        r.label.clone(),
        r.episodes.to_string(),
        r.steps.to_string(),
        format!("{:.4}", r.train_loss),
        format!(
            "{:.1} % ({}/{})",
            100.0 * r.eval.success_rate,
            r.eval.successes,
            r.eval.episodes
        ),
        format!(
            "{:.1}–{:.1} %",
            100.0 * r.eval.interval[0],
            100.0 * r.eval.interval[1]
        ),
    ]
}

/// An operator's cells: id, style, proficiency, episodes, successful, steps, quality score,
/// own-data policy success.
fn operator_cells(o: &OperatorRow) -> [String; 8] {
    [
        o.operator.clone(),
        o.style.clone(),
        o.proficiency.clone(),
        o.episodes.to_string(),
        o.successes.to_string(),
        o.steps.to_string(),
        opt(o.quality_score),
        o.own_policy_success
            .map_or_else(|| "n/a".to_owned(), |s| format!("{:.0} %", 100.0 * s)),
    ]
}

/// One HTML table row: the first `text` cells as text, the others right-aligned numbers.
fn html_row(cells: &[String], text: usize) -> String {
    let mut out = String::from("<tr>");
    for (i, c) in cells.iter().enumerate() {
        let class = if i < text { "" } else { " class=\"n\"" };
        let _ = write!(out, "<td{class}>{}</td>", esc(c));
    }
    out.push_str("</tr>");
    out
}

/// `12.3` or `n/a`.
fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.1}"))
}

impl CompareReport {
    /// The results table in Markdown.
    pub fn table_markdown(&self) -> String {
        let mut out = String::from(
            "| dataset | episodes | steps | train loss | success rate | 95 % CI |\n\
             |---|---:|---:|---:|---:|---|\n",
        );
        for r in &self.rows {
            let _ = writeln!(out, "| {} |", policy_cells(r).join(" | "));
        }
        out
    }

    /// The operators table in Markdown: what each collected, its quality score and the
    /// success of the policy trained on its data alone.
    pub fn operators_markdown(&self) -> String {
        let mut out = String::from(
            "| operator | style | proficiency | episodes | successful | steps | quality score | \
             own-data policy success |\n|---|---|---|---:|---:|---:|---:|---:|\n",
        );
        for o in &self.operators {
            let _ = writeln!(out, "| {} |", operator_cells(o).join(" | "));
        }
        out
    }

    /// Whether the quality score ranks the operators as their own-data policies do, in one
    /// sentence.
    pub fn correlation_sentence(&self) -> String {
        match &self.correlation {
            Some(c) => format!(
                "quality score vs own-data policy success over {} operators: Spearman ρ = {:.3}{}",
                c.n,
                c.rho,
                c.p_one_sided.map_or_else(String::new, |p| format!(
                    " (exact one-sided permutation p = {p:.3})"
                ))
            ),
            None => {
                let both = self
                    .operators
                    .iter()
                    .filter(|o| o.quality_score.is_some() && o.own_policy_success.is_some())
                    .count();
                format!(
                    "quality score vs own-data policy success: no rank correlation ({both} \
                     operators have both; it needs 3, and neither side may be constant)"
                )
            }
        }
    }

    /// The un-augmented row of `group`.
    fn plain(&self, group: &str) -> Option<&CompareRow> {
        self.rows
            .iter()
            .find(|r| r.group == group && !r.per_operator && r.augmentation.is_none())
    }

    /// What the table says about the expected ordering (better operators' data at least as
    /// good as worse operators'), in one sentence.
    pub fn ordering(&self) -> String {
        match (self.plain("better"), self.plain("worse")) {
            (Some(b), Some(w)) => {
                let holds = b.eval.success_rate >= w.eval.success_rate;
                let separated = b.eval.interval[0] > w.eval.interval[1];
                format!(
                    "better {:.1} % vs worse {:.1} %: the expected ordering (better ≥ worse) {}{}",
                    100.0 * b.eval.success_rate,
                    100.0 * w.eval.success_rate,
                    if holds { "holds" } else { "does NOT hold" },
                    if separated {
                        ", and the 95 % intervals do not overlap"
                    } else {
                        "; the 95 % intervals overlap"
                    }
                )
            }
            _ => "better or worse could not be trained (no successful episodes)".into(),
        }
    }

    /// The whole report in Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "# Behaviour cloning: {} on {}\n\n{} episodes per scripted operator; each policy \
             evaluated on {} seeds from {} (randomisation on). Training: {}. Success rates with \
             Wilson 95 % intervals. `+ X`: originals plus one copy augmented with X; `→ X`: \
             trained on the copies alone. Run took {:.0} s.\n",
            self.task,
            self.embodiment,
            self.episodes_per_operator,
            self.seeds,
            self.seed0,
            self.training,
            self.seconds
        );
        let _ = writeln!(out, "## Collected data ({})\n", self.dataset.display());
        out.push_str(&self.operators_markdown());
        out.push_str("\n## Policies\n\n");
        out.push_str(&self.table_markdown());
        let _ = writeln!(
            out,
            "\n{}.\n\n{}.",
            self.ordering(),
            self.correlation_sentence()
        );
        out
    }

    /// The whole report as one self-contained HTML page with an SVG bar chart.
    pub fn html(&self) -> Result<String, BcError> {
        let mut out = String::new();
        out.push_str(
            "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>corral bc compare</title>\
             <style>body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1000px;\
             padding:0 1em;color:#222}table{border-collapse:collapse;font-size:.85em}\
             th,td{border:1px solid #ddd;padding:.25em .5em}td.n{text-align:right}\
             th{background:#f4f4f4}.note{color:#555;font-size:.9em}</style></head><body>",
        );
        let _ = write!(
            out,
            "<h1>Behaviour cloning: {} on {}</h1><p class=\"note\">{} episodes per scripted \
             operator; each policy evaluated on {} seeds from {} (randomisation on). Training: \
             {}. <code>+ X</code>: originals plus one copy augmented with X; <code>→ X</code>: \
             trained on the copies alone.</p>",
            esc(&self.task),
            esc(&self.embodiment),
            self.episodes_per_operator,
            self.seeds,
            self.seed0,
            esc(&self.training)
        );
        out.push_str("<h2>Success rate per training set (95 % Wilson interval)</h2>");
        out.push_str(&self.chart()?);
        out.push_str(
            "<h2>Policies</h2><table><thead><tr><th>dataset</th><th>episodes</th><th>steps</th>\
             <th>train loss</th><th>success rate</th><th>95 % CI</th></tr></thead><tbody>",
        );
        for r in &self.rows {
            out.push_str(&html_row(&policy_cells(r), 1));
        }
        let _ = write!(
            out,
            "</tbody></table><p>{}.</p><p>{}.</p><h2>Collected data</h2><table><thead><tr>\
             <th>operator</th><th>style</th><th>proficiency</th><th>episodes</th>\
             <th>successful</th><th>steps</th><th>quality score</th>\
             <th>own-data policy success</th></tr></thead><tbody>",
            esc(&self.ordering()),
            esc(&self.correlation_sentence())
        );
        for o in &self.operators {
            out.push_str(&html_row(&operator_cells(o), 3));
        }
        out.push_str("</tbody></table></body></html>\n");
        Ok(out)
    }

    /// Horizontal bars (success rate) with error bars (Wilson 95 %), one per row, coloured by
    /// augmentation.
    fn chart(&self) -> Result<String, BcError> {
        use plotters::prelude::*;
        let n = self.rows.len();
        let labels: Vec<String> = self.rows.iter().map(|r| r.label.clone()).collect();
        let height = 80 + 26 * u32::try_from(n).unwrap_or(100).max(1);
        let kinds: Vec<Option<String>> = std::iter::once(None)
            .chain(
                self.rows
                    .iter()
                    .filter_map(|r| r.augmentation.as_ref().map(|a| a.spec.clone()))
                    .map(Some),
            )
            .fold(Vec::new(), |mut v, k| {
                if !v.contains(&k) {
                    v.push(k);
                }
                v
            });
        let err = |e: &dyn std::fmt::Display| BcError::Report(e.to_string());
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (900, height)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            #[allow(clippy::cast_precision_loss)]
            let y_range = -0.5..(n as f64 - 0.5).max(0.5);
            let mut chart = ChartBuilder::on(&root)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(260)
                .build_cartesian_2d(0.0f64..1.0, y_range)
                .map_err(|e| err(&e))?;
            let label_of = |v: &f64| {
                if (v - v.round()).abs() > 1e-6 || *v < -0.1 {
                    return String::new();
                }
                // Rounded and non-negative: the cast is exact.
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let i = v.round() as usize;
                // Row 0 at the top.
                labels
                    .get(n.saturating_sub(1).saturating_sub(i))
                    .cloned()
                    .unwrap_or_default()
            };
            chart
                .configure_mesh()
                .disable_y_mesh()
                .y_labels(n.max(1))
                .y_label_formatter(&label_of)
                .x_desc("success rate")
                .x_label_formatter(&|v| format!("{:.0} %", v * 100.0))
                .draw()
                .map_err(|e| err(&e))?;
            for (i, r) in self.rows.iter().enumerate() {
                #[allow(clippy::cast_precision_loss)]
                let y = (n - 1 - i) as f64;
                let kind = r.augmentation.as_ref().map(|a| a.spec.clone());
                let colour = Palette99::pick(kinds.iter().position(|k| *k == kind).unwrap_or(0));
                chart
                    .draw_series([Rectangle::new(
                        [(0.0, y - 0.35), (r.eval.success_rate, y + 0.35)],
                        colour.mix(0.7).filled(),
                    )])
                    .map_err(|e| err(&e))?;
                chart
                    .draw_series([ErrorBar::new_horizontal(
                        y,
                        r.eval.interval[0],
                        r.eval.success_rate,
                        r.eval.interval[1],
                        BLACK.stroke_width(2),
                        10,
                    )])
                    .map_err(|e| err(&e))?;
            }
            root.present().map_err(|e| err(&e))?;
        }
        Ok(svg)
    }
}

/// Writes `compare.md`, `compare.html` and `compare.json` into `dir`.
pub fn write_report(report: &CompareReport, dir: &Path) -> Result<(), BcError> {
    let write = |name: &str, text: String| -> Result<(), BcError> {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| BcError::io(&path, e))
    };
    write("compare.md", report.markdown())?;
    write("compare.html", report.html()?)?;
    let json =
        serde_json::to_string_pretty(report).map_err(|e| BcError::Report(format!("JSON: {e}")))?;
    write("compare.json", json + "\n")
}

/// Escapes text for HTML.
fn esc(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
