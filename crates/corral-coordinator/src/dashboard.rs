//! The read-only web dashboard: the coordinator's [`Status`] as an auto-refreshing page.
//!
//! Two routes, both read-only:
//! - `GET /` — one self-contained HTML page (markup, style and a small script embedded in the
//!   binary; nothing fetched from elsewhere). The script loads `status.json` every second and
//!   redraws the operators, plan and workers tables. Every value reaches the page through
//!   `textContent`, never as markup, so ids and labels from the config cannot inject HTML. If the
//!   coordinator stops answering, the page keeps the last status and says since when it is stale.
//! - `GET /status.json` — the current [`Status`], exactly as `corral status --json` prints it.
//!
//! The coordinator owns the status and publishes every change into a [`watch`] channel; the
//! dashboard only reads the latest value, so a slow browser never holds the coordinator back.
//!
//! ```no_run
//! # async fn demo(status: tokio::sync::watch::Receiver<corral_wire::coordinator_to_client::Status>) -> std::io::Result<()> {
//! let listener = tokio::net::TcpListener::bind("127.0.0.1:8080").await?;
//! corral_coordinator::serve_dashboard(listener, status, std::future::pending()).await
//! # }
//! ```

use std::future::Future;

use axum::Json;
use axum::Router;
use axum::extract::State;
use axum::http::header;
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use corral_wire::coordinator_to_client::Status;
use tokio::sync::watch;

/// Serves the dashboard on `listener` until `shutdown` resolves, then finishes the requests in
/// flight and returns. Taking a bound listener lets the caller pick the address (tests bind
/// `127.0.0.1:0`) and report bind errors itself.
///
/// # Errors
/// Only what accepting connections on `listener` fails with.
pub async fn serve(
    listener: tokio::net::TcpListener,
    status: watch::Receiver<Status>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if let Ok(addr) = listener.local_addr() {
        tracing::info!(%addr, "dashboard at http://{addr}/");
    }
    axum::serve(listener, router(status))
        .with_graceful_shutdown(shutdown)
        .await
}

fn router(status: watch::Receiver<Status>) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/status.json", get(status_json))
        .with_state(status)
}

/// Both answers are live data: no cache may keep them.
const NO_STORE: (header::HeaderName, &str) = (header::CACHE_CONTROL, "no-store");

async fn status_json(State(status): State<watch::Receiver<Status>>) -> impl IntoResponse {
    // Clone out of the channel so its read lock is not held while serializing.
    let current = status.borrow().clone();
    ([NO_STORE], Json(current))
}

async fn page() -> impl IntoResponse {
    (
        [
            NO_STORE,
            // Defence in depth on top of textContent: the page may run only its own inline
            // script and style, and talk only to this server.
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; \
                 connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'",
            ),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        Html(PAGE),
    )
}

/// The whole page. Plain HTML and JavaScript, no build step. Progress texts (`3 / 10`, `40%`,
/// `25:00`) match what `corral status` prints.
const PAGE: &str = r##"<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>corral status</title>
<style>
  body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5rem; color: #222; }
  h1 { font-size: 1.3rem; margin: 0 0 .25rem; }
  h2 { font-size: 1.05rem; margin: 1.5rem 0 .4rem; }
  table { border-collapse: collapse; }
  th, td { text-align: left; padding: .25rem .75rem; border-bottom: 1px solid #ddd; white-space: nowrap; }
  th { font-weight: 600; color: #555; }
  .num { text-align: right; font-variant-numeric: tabular-nums; }
  .bar { position: relative; width: 14rem; height: 1.2rem; background: #e8e8e8; border-radius: 3px; overflow: hidden; }
  .bar .fill { position: absolute; left: 0; top: 0; bottom: 0; background: #6a9fd8; }
  .bar.met .fill { background: #3c9a5f; }
  .bar.full .fill { background: #d9a227; }
  .bar .label { position: relative; padding-left: .4rem; font-size: .85rem; line-height: 1.2rem; font-variant-numeric: tabular-nums; }
  .empty { color: #888; font-style: italic; }
  #meta.stale { color: #b00020; font-weight: 600; }
  .state-in_session { color: #1d6b3a; }
  .state-on_break { color: #8a5a00; }
  .state-daily_cap { color: #b00020; }
</style>
</head>
<body>
<h1>corral</h1>
<p id="meta">loading status…</p>

<h2>Operators</h2>
<table id="operators">
  <thead><tr><th>operator</th><th>proficiency</th><th>state</th><th>session</th>
    <th class="num">session left</th><th class="num">break left</th><th class="num">today</th>
    <th class="num">episodes</th></tr></thead>
  <tbody></tbody>
</table>

<h2>Plan</h2>
<table id="plan">
  <thead><tr><th>task</th><th>embodiment</th><th>successes / target</th>
    <th class="num">committed</th><th class="num">operators / min</th>
    <th class="num">top share</th></tr></thead>
  <tbody></tbody>
</table>

<h2>Workers</h2>
<table id="workers">
  <thead><tr><th>worker</th><th>sessions / capacity</th></tr></thead>
  <tbody></tbody>
</table>

<noscript><p>This page draws its tables with JavaScript; the same data is at
  <a href="status.json">status.json</a>.</p></noscript>

<script>
"use strict";
const REFRESH_MS = 1000;
let lastOk = null;

// Seconds as m:ss or h:mm:ss; "–" when absent.
function dur(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "\u2013";
  s = Math.max(0, Math.round(s));
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), sec = s % 60;
  const two = (n) => String(n).padStart(2, "0");
  return h > 0 ? h + ":" + two(m) + ":" + two(sec) : m + ":" + two(sec);
}

function percent(x) {
  return Number.isFinite(x) ? Math.round(x * 100) + "%" : "\u2013";
}

function cell(tr, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

// A bar with its text, e.g. "3 / 10", classed `whenFull` once done >= total (a met plan line
// is good news, a full worker is not).
function barCell(tr, done, total, whenFull) {
  const td = cell(tr, "");
  const bar = document.createElement("div");
  bar.className = "bar" + (total > 0 && done >= total ? " " + whenFull : "");
  const fill = document.createElement("div");
  fill.className = "fill";
  const frac = total > 0 ? Math.min(1, done / total) : 0;
  fill.style.width = Math.round(frac * 100) + "%";
  const label = document.createElement("span");
  label.className = "label";
  label.textContent = done + " / " + total;
  bar.append(fill, label);
  td.appendChild(bar);
  return td;
}

function fillTable(id, rows, render) {
  const tbody = document.querySelector("#" + id + " tbody");
  const columns = document.querySelectorAll("#" + id + " thead th").length;
  const trs = rows.map((row) => {
    const tr = document.createElement("tr");
    render(tr, row);
    return tr;
  });
  if (trs.length === 0) {
    const tr = document.createElement("tr");
    const td = cell(tr, "none", "empty");
    td.colSpan = columns;
    trs.push(tr);
  }
  tbody.replaceChildren(...trs);
}

function render(s) {
  fillTable("operators", s.operators, (tr, o) => {
    tr.dataset.operator = o.operator_id;
    cell(tr, o.operator_id);
    cell(tr, o.proficiency);
    cell(tr, o.state, "state-" + o.state);
    cell(tr, o.session_id === null ? "\u2013" : o.session_id);
    cell(tr, dur(o.session_left_s), "num");
    cell(tr, dur(o.break_left_s), "num");
    cell(tr, dur(o.today_s), "num");
    cell(tr, String(o.committed), "num");
  });
  fillTable("plan", s.plan, (tr, p) => {
    tr.dataset.task = p.task_id;
    tr.dataset.embodiment = p.embodiment;
    cell(tr, p.task_id);
    cell(tr, p.embodiment);
    barCell(tr, p.successes, p.target, "met");
    cell(tr, String(p.committed), "num");
    cell(tr, p.operators + " / " + p.min_operators, "num");
    cell(tr, percent(p.top_share), "num");
  });
  fillTable("workers", s.workers, (tr, w) => {
    tr.dataset.worker = w.worker_id;
    cell(tr, w.worker_id);
    barCell(tr, w.sessions, w.capacity, "full");
  });
  const met = s.plan.filter((p) => p.successes >= p.target).length;
  const taken = new Date(s.at_ns / 1e6).toLocaleTimeString();
  const meta = document.getElementById("meta");
  meta.className = "";
  meta.textContent = (s.plan_complete ? "plan complete" : "plan in progress") +
    " \u00b7 " + met + " of " + s.plan.length + " lines met \u00b7 " +
    s.operators.filter((o) => o.state === "in_session").length + " operators in session \u00b7 " +
    "status of " + taken;
}

async function refresh() {
  try {
    const response = await fetch("status.json", { cache: "no-store" });
    if (!response.ok) throw new Error("HTTP " + response.status);
    render(await response.json());
    lastOk = new Date();
  } catch (e) {
    const meta = document.getElementById("meta");
    meta.className = "stale";
    meta.textContent = "coordinator not answering (" + e.message + ")" +
      (lastOk ? "; showing the status of " + lastOk.toLocaleTimeString() : "");
  } finally {
    setTimeout(refresh, REFRESH_MS);
  }
}
refresh();
</script>
</body>
</html>
"##;
