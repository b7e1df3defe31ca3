//! The audit as one self-contained HTML page: inline CSS, the report's tables, and plots drawn
//! with `plotters` as inline SVG. No script, no external stylesheet, font or image, so the file
//! can be mailed, archived next to the dataset and opened offline.
//!
//! Tables: operators (with the quality score), task × embodiment, style bias, operator flags,
//! style profiles, outlier episodes, plan completion, validation. Plots (one `<svg>` each):
//! success rate per operator with its Wilson 95 % interval; box plots per operator of episode
//! length, action magnitude and jerk; a box plot of operator → worker latency per operator;
//! episodes per task × embodiment stacked by operator.

use std::fmt::Write as _;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{AuditReport, EpisodeMetrics, Metric, PlanCount};
use crate::DatasetError;

/// Plot size, pixels.
const PLOT_W: u32 = 760;
const PLOT_H: u32 = 340;

const CSS: &str = "\
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2em auto;max-width:1100px;\
color:#222;padding:0 1em}\
h1{font-size:1.5em}h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ddd}\
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}\
th,td{border:1px solid #ddd;padding:.25em .5em;text-align:left}\
td.n{text-align:right;font-variant-numeric:tabular-nums}th{background:#f4f4f4}\
.flag{color:#a40000}.ok{color:#2b6b2b}.note{color:#555;font-size:.85em}\
figure{margin:1em 0}figcaption{font-size:.85em;color:#555}";

fn report_error(e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Report {
        reason: e.to_string(),
    }
}

/// Escapes text for HTML element content and attribute values.
fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Appends `<table>` with headers and rows; cells that look numeric are right-aligned.
fn html_table(out: &mut String, headers: &[&str], rows: &[Vec<String>]) {
    out.push_str("<table><thead><tr>");
    for h in headers {
        let _ = write!(out, "<th>{}</th>", esc(h));
    }
    out.push_str("</tr></thead><tbody>");
    for row in rows {
        out.push_str("<tr>");
        for cell in row {
            let numeric = cell == "n/a" || cell.starts_with(|c: char| c.is_ascii_digit());
            let class = if numeric { " class=\"n\"" } else { "" };
            let _ = write!(out, "<td{class}>{}</td>", esc(cell));
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>\n");
}

/// Draws into a fresh SVG string of the plot size.
fn svg(
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), DatasetError>,
) -> Result<String, DatasetError> {
    let mut buffer = String::new();
    {
        let root = SVGBackend::with_string(&mut buffer, (PLOT_W, PLOT_H)).into_drawing_area();
        root.fill(&WHITE).map_err(report_error)?;
        draw(&root)?;
        root.present().map_err(report_error)?;
    }
    Ok(buffer)
}

/// Label of the category at x position `v` (categories sit on integers 0, 1, …).
fn category_label(names: &[String], v: f64) -> String {
    if (v - v.round()).abs() > 1e-6 || v < -0.1 {
        return String::new();
    }
    // Rounded, non-negative and small: the cast is exact.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let i = v.round() as usize;
    names.get(i).cloned().unwrap_or_default()
}

#[allow(clippy::cast_precision_loss)]
fn x_range(n: usize) -> std::ops::Range<f64> {
    -0.5..(n as f64 - 0.5).max(0.5)
}

/// `[lo, hi]` padded by 5 %, never empty.
fn padded(lo: f64, hi: f64) -> std::ops::Range<f64> {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && lo <= hi {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let pad = ((hi - lo) * 0.05).max(1e-9).max(hi.abs() * 1e-6);
    (lo - pad)..(hi + pad)
}

/// Success rate per operator (bars) with the Wilson 95 % interval (error bars).
fn success_plot(report: &AuditReport) -> Result<String, DatasetError> {
    let names: Vec<String> = report
        .operators
        .iter()
        .map(|o| o.operator_id.clone())
        .collect();
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Success rate per operator (95 % Wilson interval)",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x_range(names.len()), 0.0f64..1.0)
            .map_err(report_error)?;
        let label = |v: &f64| category_label(&names, *v);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(names.len().max(1))
            .x_label_formatter(&label)
            .y_desc("success rate")
            .y_label_formatter(&|v| format!("{:.0} %", v * 100.0))
            .draw()
            .map_err(report_error)?;
        for (i, o) in report.operators.iter().enumerate() {
            #[allow(clippy::cast_precision_loss)]
            let x = i as f64;
            let color = Palette99::pick(i);
            if let Some(r) = o.success_rate {
                chart
                    .draw_series([Rectangle::new(
                        [(x - 0.3, 0.0), (x + 0.3, r)],
                        color.mix(0.6).filled(),
                    )])
                    .map_err(report_error)?;
            }
            if let (Some(r), Some(ci)) = (o.success_rate, o.success_interval) {
                chart
                    .draw_series([ErrorBar::new_vertical(
                        x,
                        ci.low,
                        r,
                        ci.high,
                        BLACK.stroke_width(2),
                        12,
                    )])
                    .map_err(report_error)?;
            }
        }
        Ok(())
    })
}

/// Five-number summary for a box plot: whiskers at the most extreme values within 1.5 IQR of
/// the box, values beyond them returned as outliers.
struct BoxStats {
    q1: f64,
    median: f64,
    q3: f64,
    low: f64,
    high: f64,
    outliers: Vec<f64>,
}

fn box_stats(values: &[f64]) -> Option<BoxStats> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let q1 = corral_wire::quantile::quantile_sorted(&sorted, 0.25)?;
    let median = corral_wire::quantile::quantile_sorted(&sorted, 0.5)?;
    let q3 = corral_wire::quantile::quantile_sorted(&sorted, 0.75)?;
    let iqr = q3 - q1;
    let (fence_lo, fence_hi) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
    let inside: Vec<f64> = sorted
        .iter()
        .copied()
        .filter(|v| *v >= fence_lo && *v <= fence_hi)
        .collect();
    Some(BoxStats {
        q1,
        median,
        q3,
        low: inside.first().copied().unwrap_or(q1),
        high: inside.last().copied().unwrap_or(q3),
        outliers: sorted
            .iter()
            .copied()
            .filter(|v| *v < fence_lo || *v > fence_hi)
            .collect(),
    })
}

/// One box per category (operators without values get none).
fn box_plot(
    caption: &str,
    y_desc: &str,
    names: &[String],
    values: &[Vec<f64>],
) -> Result<String, DatasetError> {
    let all = values.iter().flatten().copied().filter(|v| v.is_finite());
    let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x_range(names.len()), padded(lo, hi))
            .map_err(report_error)?;
        let label = |v: &f64| category_label(names, *v);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(names.len().max(1))
            .x_label_formatter(&label)
            .y_desc(y_desc)
            .draw()
            .map_err(report_error)?;
        for (i, v) in values.iter().enumerate() {
            let Some(b) = box_stats(v) else { continue };
            #[allow(clippy::cast_precision_loss)]
            let x = i as f64;
            let color = Palette99::pick(i);
            let line = BLACK.stroke_width(1);
            chart
                .draw_series([
                    Rectangle::new(
                        [(x - 0.25, b.q1), (x + 0.25, b.q3)],
                        color.mix(0.5).filled(),
                    ),
                    Rectangle::new([(x - 0.25, b.q1), (x + 0.25, b.q3)], line),
                ])
                .map_err(report_error)?;
            chart
                .draw_series([
                    PathElement::new(
                        [(x - 0.25, b.median), (x + 0.25, b.median)],
                        BLACK.stroke_width(2),
                    ),
                    PathElement::new([(x, b.q3), (x, b.high)], line),
                    PathElement::new([(x, b.q1), (x, b.low)], line),
                    PathElement::new([(x - 0.1, b.high), (x + 0.1, b.high)], line),
                    PathElement::new([(x - 0.1, b.low), (x + 0.1, b.low)], line),
                ])
                .map_err(report_error)?;
            chart
                .draw_series(
                    b.outliers
                        .iter()
                        .map(|&y| Circle::new((x, y), 3, color.stroke_width(1))),
                )
                .map_err(report_error)?;
        }
        Ok(())
    })
}

/// Episodes per task × embodiment, stacked by operator.
fn stacked_plot(report: &AuditReport) -> Result<String, DatasetError> {
    let groups: Vec<String> = report
        .groups
        .iter()
        .map(|g| format!("{}/{}", g.task_id, g.embodiment))
        .collect();
    #[allow(clippy::cast_precision_loss)]
    let most = report
        .groups
        .iter()
        .map(|g| g.episodes)
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    svg(|root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Episodes per task × embodiment and operator",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x_range(groups.len()), 0.0..most * 1.05)
            .map_err(report_error)?;
        let label = |v: &f64| category_label(&groups, *v);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(groups.len().max(1))
            .x_label_formatter(&label)
            .y_desc("episodes")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(report_error)?;
        let mut bottoms = vec![0.0f64; report.groups.len()];
        for (i, o) in report.operators.iter().enumerate() {
            let color = Palette99::pick(i);
            let mut bars = Vec::new();
            for (g, group) in report.groups.iter().enumerate() {
                let Some(&n) = group.per_operator.get(&o.operator_id) else {
                    continue;
                };
                #[allow(clippy::cast_precision_loss)]
                let (x, n) = (g as f64, n as f64);
                bars.push(Rectangle::new(
                    [(x - 0.35, bottoms[g]), (x + 0.35, bottoms[g] + n)],
                    color.mix(0.8).filled(),
                ));
                bottoms[g] += n;
            }
            chart
                .draw_series(bars)
                .map_err(report_error)?
                .label(o.operator_id.as_str())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], color.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(report_error)?;
        Ok(())
    })
}

fn per_operator(
    report: &AuditReport,
    value: impl Fn(&EpisodeMetrics) -> Vec<f64>,
) -> Vec<Vec<f64>> {
    report
        .operators
        .iter()
        .map(|o| {
            report
                .episode_metrics
                .iter()
                .filter(|e| e.operator_id == o.operator_id)
                .flat_map(&value)
                .collect()
        })
        .collect()
}

/// Renders the report as one self-contained HTML page.
pub fn render_html(report: &AuditReport) -> Result<String, DatasetError> {
    let names: Vec<String> = report
        .operators
        .iter()
        .map(|o| o.operator_id.clone())
        .collect();
    let metric = |m: Metric| per_operator(report, move |e| m.of(e).into_iter().collect());
    let latency = per_operator(report, |e| {
        e.latencies_ns
            .iter()
            .map(|&ns| {
                #[allow(clippy::cast_precision_loss)]
                let ms = ns as f64 / 1e6;
                ms
            })
            .collect()
    });
    let plots = [
        (
            success_plot(report)?,
            "Bars: share of successful episodes; whiskers: Wilson 95 % interval.",
        ),
        (
            box_plot(
                "Episode length per operator",
                "steps",
                &names,
                &metric(Metric::Length),
            )?,
            "Box: quartiles and median; whiskers: most extreme episode within 1.5 IQR; circles: beyond.",
        ),
        (
            box_plot(
                "Action magnitude per operator",
                "mean |a| / bound",
                &names,
                &metric(Metric::ActionMagnitude),
            )?,
            "Per episode: mean |a| per dimension divided by the action space's bound (1 = at the bound).",
        ),
        (
            box_plot(
                "Jerk per operator",
                "mean |Δ²a| / range per step²",
                &names,
                &metric(Metric::Jerk),
            )?,
            "Per episode: mean second difference of the commanded action per control step², divided by the dimension's range.",
        ),
        (
            box_plot(
                "Operator → worker latency per operator",
                "ms",
                &names,
                &latency,
            )?,
            "worker_received_ns − operator_sent_ns per distinct action; clocks of different machines, so offsets add in.",
        ),
        (
            stacked_plot(report)?,
            "Each colour is one operator; a tall single colour is one person's style dominating a task.",
        ),
    ];

    let mut out = String::new();
    out.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"/>");
    let _ = writeln!(
        out,
        "<title>corral dataset audit: {}</title><style>{CSS}</style></head><body>",
        esc(&report.dataset)
    );
    let _ = writeln!(
        out,
        "<h1>Dataset audit</h1><p><code>{}</code>: {} episodes, {} steps, {} operators, {} task × \
         embodiment pairs.</p>",
        esc(&report.dataset),
        report.episodes,
        report.steps,
        report.operators.len(),
        report.groups.len()
    );

    out.push_str("<h2>Operators</h2>\n");
    let rows: Vec<Vec<String>> = report
        .operators
        .iter()
        .map(AuditReport::operator_cells)
        .collect();
    html_table(&mut out, &AuditReport::OPERATOR_HEADERS, &rows);
    out.push_str(
        "<p class=\"note\">|a| and jerk are normalised by the action space's bounds, so robots \
         compare. clip %: commanded steps outside the bounds; idle %: steps commanding no motion. \
         quality: 0–100, 50 = on par with the other operators of the same task × embodiment \
         (success, time to success, jerk, clip rate and idle share, each against the others). \
         Latency compares the operator's and the worker's clocks, which may belong to different \
         machines. Rates are n/a for lockstep episodes.</p>\n",
    );

    out.push_str("<h2>Task × embodiment</h2>\n");
    let rows: Vec<Vec<String>> = report.groups.iter().map(AuditReport::group_cells).collect();
    html_table(&mut out, &AuditReport::GROUP_HEADERS, &rows);

    out.push_str("<h2>Style bias</h2>\n");
    if report.bias_flags.is_empty() {
        out.push_str("<p class=\"ok\">No flags.</p>\n");
    } else {
        out.push_str("<ul>");
        for b in &report.bias_flags {
            let _ = write!(
                out,
                "<li class=\"flag\">{}</li>",
                esc(&AuditReport::bias_text(b))
            );
        }
        out.push_str("</ul>\n");
    }

    let _ = write!(
        out,
        "<h2>Operator flags</h2>\n<p class=\"note\">Quality only: an operator whose median \
         chatter, clip rate or idle share is at least {}×, {}× or {}× the other operators' \
         reference and {} spreads above it, or whose success rate's Wilson interval lies below \
         theirs, with at least {} of its episodes and {} of theirs in the same task × \
         embodiment.</p>\n",
        report.options.flag_ratios.chatter,
        report.options.flag_ratios.clip_rate,
        report.options.flag_ratios.idle_share,
        report.options.flag_z,
        report.options.operator_min_episodes,
        report.options.others_min_episodes
    );
    if report.operator_flags.is_empty() {
        out.push_str("<p class=\"ok\">None.</p>\n");
    } else {
        out.push_str("<ul>");
        for flag in &report.operator_flags {
            let _ = write!(
                out,
                "<li class=\"flag\">{}</li>",
                esc(&AuditReport::flag_text(flag))
            );
        }
        out.push_str("</ul>\n");
    }

    out.push_str(
        "<h2>Style profiles</h2>\n<p class=\"note\">How each operator drives against the other \
         operators of the same task × embodiment (ratio of medians; episodes of the operator / of \
         the others). A profile, never a flag.</p>\n",
    );
    if report.style_profiles.is_empty() {
        out.push_str("<p class=\"ok\">No task × embodiment shared by two operators.</p>\n");
    } else {
        let rows: Vec<Vec<String>> = report
            .style_profiles
            .iter()
            .map(AuditReport::style_cells)
            .collect();
        html_table(&mut out, &AuditReport::STYLE_HEADERS, &rows);
    }

    let _ = write!(
        out,
        "<h2>Outlier episodes</h2>\n<p class=\"note\">Floored z-score (median within each task × \
         embodiment; spread 1.4826·MAD, at least {} % of the median and the metric's floor) above \
         {} in absolute value, and at least {}× from the median.</p>\n",
        report.options.spread_relative_floor * 100.0,
        report.options.outlier_z,
        report.options.outlier_ratio
    );
    if report.outliers.is_empty() {
        out.push_str("<p class=\"ok\">None.</p>\n");
    } else {
        let rows: Vec<Vec<String>> = report
            .outliers
            .iter()
            .map(AuditReport::outlier_cells)
            .collect();
        html_table(&mut out, &AuditReport::OUTLIER_HEADERS, &rows);
    }

    if let Some(plan) = &report.plan {
        let mode = match plan.count {
            PlanCount::Successes => "successful episodes",
            PlanCount::Committed => "committed episodes",
        };
        let _ = write!(
            out,
            "<h2>Plan completion</h2>\n<p class=\"note\">Counting {mode}; aborted episodes never count.</p>\n"
        );
        let rows: Vec<Vec<String>> = plan.lines.iter().map(AuditReport::plan_cells).collect();
        html_table(&mut out, &AuditReport::PLAN_HEADERS, &rows);
        for (task, embodiment) in &plan.unplanned {
            let _ = writeln!(
                out,
                "<p class=\"note\">Not in the plan: {} on {}.</p>",
                esc(task),
                esc(embodiment)
            );
        }
    }

    out.push_str("<h2>Validation</h2>\n");
    if report.validation.available {
        let v = &report.validation;
        let _ = writeln!(
            out,
            "<p>Current gate v{}: {} pass, {} fail.</p>",
            v.gate_version,
            v.passed,
            v.quarantined.len()
        );
        if !v.judged_differently.is_empty() {
            let _ = writeln!(
                out,
                "<p class=\"note\">Stored at commit: {} passed, {} quarantined. Judged \
                 differently now: {}.</p>",
                v.stored_passed,
                v.stored_quarantined,
                esc(&v.judged_differently.join(", "))
            );
        }
        let rows: Vec<Vec<String>> = report
            .validation
            .reasons
            .iter()
            .map(|(r, n)| vec![r.clone(), n.to_string()])
            .collect();
        html_table(&mut out, &["reason", "episodes"], &rows);
        let rows: Vec<Vec<String>> = report
            .validation
            .quarantined
            .iter()
            .map(|q| {
                vec![
                    q.episode_id.clone(),
                    q.operator_id.clone(),
                    q.reasons.join("; "),
                ]
            })
            .collect();
        html_table(&mut out, &["episode", "operator", "reasons"], &rows);
    } else {
        let _ = writeln!(out, "<p>{}</p>", esc(AuditReport::NO_VALIDATION));
    }
    if !report.unreadable.is_empty() {
        out.push_str("<h2>Unreadable episodes</h2>\n");
        let rows: Vec<Vec<String>> = report
            .unreadable
            .iter()
            .map(|u| vec![u.episode_id.clone(), u.error.clone()])
            .collect();
        html_table(&mut out, &["episode", "error"], &rows);
    }

    out.push_str("<h2>Plots</h2>\n");
    for (svg, caption) in plots {
        let _ = writeln!(
            out,
            "<figure>{svg}<figcaption>{}</figcaption></figure>",
            esc(caption)
        );
    }
    out.push_str("</body></html>\n");
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_stats_clamps_whiskers_to_data_and_separates_outliers() {
        let b = box_stats(&[1.0, 2.0, 3.0, 4.0, 100.0]).unwrap();
        assert_eq!((b.q1, b.median, b.q3), (2.0, 3.0, 4.0));
        assert_eq!((b.low, b.high), (1.0, 4.0));
        assert_eq!(b.outliers, vec![100.0]);
        assert!(box_stats(&[]).is_none());
    }

    #[test]
    fn escaping_covers_markup_characters() {
        assert_eq!(
            esc("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
    }
}
