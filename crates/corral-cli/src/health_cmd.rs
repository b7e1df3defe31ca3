//! `corral health`: is a role up? One check, one line on stdout, exit status 0 if healthy.
//!
//! Container images of corral have no shell and no curl, so their health checks run the
//! binary itself: `corral health router` (a client session to the router opens),
//! `corral health coordinator` (it answers a status request), `corral health archiver` and
//! `corral health worker` (their liveliness tokens are on the bus; a worker's id defaults as
//! `corral worker` resolves it: the config file, else the host name, i.e. the container's) and
//! `corral health http ADDR` (an HTTP endpoint such as the gateway's page answers 2xx).

use std::io::{Read as _, Write as _};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use corral_bus::{Bus, BusConfig, Presence, keys};
use corral_wire::Message;

use crate::config::{self, FileConfig};
use crate::role_args::{BusArgs, WorkerArgs};

#[derive(Debug, Args)]
pub struct HealthArgs {
    #[command(subcommand)]
    pub target: HealthTarget,
}

#[derive(Debug, Subcommand)]
pub enum HealthTarget {
    /// The router accepts a client session.
    Router(BusCheck),
    /// The coordinator answers a status request.
    Coordinator(BusCheck),
    /// The archiver's liveliness token is on the bus.
    Archiver(BusCheck),
    /// A worker's liveliness token is on the bus.
    Worker(WorkerCheck),
    /// An HTTP endpoint answers with a 2xx status (the gateway's page, the dashboard).
    Http(HttpCheck),
}

#[derive(Debug, Args)]
pub struct BusCheck {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Unhealthy if the check has not passed within this many seconds.
    #[arg(long, default_value_t = 5)]
    pub timeout_s: u64,
}

#[derive(Debug, Args)]
pub struct WorkerCheck {
    #[command(flatten)]
    pub check: BusCheck,
    /// The worker's id. Default: as `corral worker` resolves it (config file, else host name).
    #[arg(long)]
    pub id: Option<String>,
}

#[derive(Debug, Args)]
pub struct HttpCheck {
    /// HOST:PORT of the endpoint, e.g. 127.0.0.1:8090.
    pub addr: String,
    /// Path to request.
    #[arg(long, default_value = "/")]
    pub path: String,
    /// Unhealthy if no 2xx answer arrived within this many seconds.
    #[arg(long, default_value_t = 5)]
    pub timeout_s: u64,
}

/// What a bus check looks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Probe {
    /// A session to the router opens.
    Router,
    /// The coordinator answers `StatusRequest`.
    Coordinator,
    /// A liveliness token with this key is alive; `what` names it in messages.
    Alive { key: String, what: String },
}

pub async fn run(args: HealthArgs, file: &FileConfig) -> anyhow::Result<()> {
    let line = match args.target {
        HealthTarget::Router(c) => bus_check(&c, file, Probe::Router, "router").await?,
        HealthTarget::Coordinator(c) => {
            bus_check(&c, file, Probe::Coordinator, "coordinator").await?
        }
        HealthTarget::Archiver(c) => {
            let probe = Probe::Alive {
                key: keys::ALIVE_ARCHIVER.to_string(),
                what: "archiver".into(),
            };
            bus_check(&c, file, probe, "archiver").await?
        }
        HealthTarget::Worker(w) => {
            let as_worker = WorkerArgs {
                bus: w.check.bus.clone(),
                id: w.id.clone(),
                capacity: None,
                coordinator_key: None,
                key: None,
            };
            let id = config::worker(&as_worker, file)
                .context("while resolving the worker's id")?
                .worker_id;
            let probe = Probe::Alive {
                key: keys::alive_worker(&id),
                what: format!("worker {id}"),
            };
            // Under TLS each worker presents its own certificate.
            let identity = corral_bus::security::worker_identity(&id);
            bus_check(&w.check, file, probe, &identity).await?
        }
        HealthTarget::Http(h) => {
            let wait = timeout(h.timeout_s)?;
            tokio::task::spawn_blocking(move || http_get(&h.addr, &h.path, wait))
                .await
                .context("the HTTP check stopped")??
        }
    };
    println!("healthy: {line}");
    Ok(())
}

fn timeout(seconds: u64) -> anyhow::Result<Duration> {
    if seconds == 0 || seconds > 3600 {
        bail!("--timeout-s must be within 1..=3600, got {seconds}");
    }
    Ok(Duration::from_secs(seconds))
}

/// `identity`: the certificate the check presents under TLS unless `--identity` says otherwise
/// (the role's own: the check runs beside it, in its container).
async fn bus_check(
    check: &BusCheck,
    file: &FileConfig,
    probe: Probe,
    identity: &str,
) -> anyhow::Result<String> {
    let wait = timeout(check.timeout_s)?;
    let bus = config::bus_as(&check.bus, file, config::client_default(), identity)?;
    probe_within(bus, probe, wait).await
}

/// Runs `probe` against the bus with one deadline for joining it and for the answer.
///
/// A role's bus retries an unreachable router forever and Zenoh's open then blocks the thread
/// polling it, so the probe runs on a thread and runtime of its own (as `corral status` does);
/// if it is still stuck at the deadline the check fails, and process exit ends that thread.
pub async fn probe_within(bus: BusConfig, probe: Probe, wait: Duration) -> anyhow::Result<String> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let endpoints = bus.connect.join(", ");
    std::thread::Builder::new()
        .name("corral-health".into())
        .spawn(move || {
            let result = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .build()
                .context("while starting the health-check runtime")
                .and_then(|rt| rt.block_on(probe_bus(&bus, &probe, wait)));
            // The receiver is gone only if the check already gave up.
            let _ = tx.send(result);
        })
        .context("while starting the health-check thread")?;
    match tokio::time::timeout(wait, rx).await {
        Ok(Ok(result)) => result,
        Ok(Err(_)) => bail!("the health-check thread stopped without an answer"),
        Err(_) => bail!(
            "unhealthy: no answer within {} s (router at {endpoints})",
            wait.as_secs()
        ),
    }
}

/// How much earlier than the overall deadline the probe itself gives up, so that a router that
/// answers but a role that does not is reported as such.
const MARGIN: Duration = Duration::from_millis(250);

async fn probe_bus(bus: &BusConfig, probe: &Probe, wait: Duration) -> anyhow::Result<String> {
    let started = std::time::Instant::now();
    let session = Bus::open(bus).await.context("while joining the bus")?;
    let wait = wait
        .saturating_sub(started.elapsed() + MARGIN)
        .max(Duration::from_millis(50));
    let result = match probe {
        Probe::Router => Ok(format!("router reachable at {}", bus.connect.join(", "))),
        Probe::Coordinator => coordinator(&session, wait).await,
        Probe::Alive { key, what } => alive(&session, key, what, wait).await,
    };
    session.close().await;
    result
}

async fn coordinator(bus: &Bus, wait: Duration) -> anyhow::Result<String> {
    let reply = bus
        .query(keys::COORDINATOR_STATUS, &Message::StatusRequest, wait)
        .await
        .context("unhealthy: the coordinator did not answer a status request")?;
    match reply {
        Message::Status(s) => Ok(format!(
            "coordinator answers: {} operators, {} workers, plan {}",
            s.operators.len(),
            s.workers.len(),
            if s.plan_complete {
                "complete"
            } else {
                "in progress"
            }
        )),
        other => bail!(
            "unhealthy: the coordinator answered {} instead of Status",
            other.kind()
        ),
    }
}

async fn alive(bus: &Bus, key: &str, what: &str, wait: Duration) -> anyhow::Result<String> {
    let watch = bus
        .watch_alive(key)
        .await
        .with_context(|| format!("while watching {key}"))?;
    // Tokens alive already arrive first (history); a `Left` for our key means it is gone.
    let seen = tokio::time::timeout(wait, async {
        while let Some(p) = watch.recv().await {
            if p == Presence::Joined(key.to_string()) {
                return true;
            }
        }
        false
    })
    .await;
    match seen {
        Ok(true) => Ok(format!("{what} alive ({key})")),
        _ => bail!("unhealthy: {what} is not on the bus (no liveliness token {key})"),
    }
}

/// `GET path` on `addr` over HTTP/1.0; healthy on a 2xx status line.
pub fn http_get(addr: &str, path: &str, wait: Duration) -> anyhow::Result<String> {
    if !path.starts_with('/') || path.chars().any(|c| c.is_whitespace() || c.is_control()) {
        bail!("--path must start with `/` and hold no spaces or control characters");
    }
    let target = addr
        .to_socket_addrs()
        .with_context(|| format!("`{addr}` is not a HOST:PORT address"))?
        .next()
        .with_context(|| format!("`{addr}` resolves to no address"))?;
    let mut stream = TcpStream::connect_timeout(&target, wait)
        .with_context(|| format!("unhealthy: cannot connect to {addr}"))?;
    stream.set_read_timeout(Some(wait)).context("socket")?;
    stream.set_write_timeout(Some(wait)).context("socket")?;
    let request = format!("GET {path} HTTP/1.0\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    stream
        .write_all(request.as_bytes())
        .with_context(|| format!("unhealthy: cannot send the request to {addr}"))?;
    // The status line is all we need; read until its end or a small limit.
    let mut head = Vec::new();
    let mut buf = [0u8; 256];
    while !head.contains(&b'\n') && head.len() < 4096 {
        let n = stream
            .read(&mut buf)
            .with_context(|| format!("unhealthy: no answer from {addr}"))?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&head);
    let status_line = text.lines().next().unwrap_or("").trim().to_string();
    let code = status_line
        .strip_prefix("HTTP/1.")
        .and_then(|rest| rest.split_whitespace().nth(1))
        .and_then(|c| c.parse::<u16>().ok());
    match code {
        Some(c) if (200..300).contains(&c) => Ok(format!("http://{addr}{path} answers {c}")),
        Some(c) => bail!("unhealthy: http://{addr}{path} answers {c}"),
        None => bail!(
            "unhealthy: http://{addr}{path} did not answer HTTP (got {:?})",
            status_line.chars().take(80).collect::<String>()
        ),
    }
}

#[cfg(test)]
mod tests {
    use std::io::{BufRead as _, BufReader};
    use std::net::TcpListener;

    use super::*;

    /// Serves one request per answer in `answers`, then stops.
    fn http_server(answers: Vec<&'static str>) -> String {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap().to_string();
        std::thread::spawn(move || {
            for answer in answers {
                let Ok((mut stream, _)) = listener.accept() else {
                    return;
                };
                // The whole request (up to its empty line), then the answer.
                let mut reader = BufReader::new(stream.try_clone().unwrap());
                let mut first = String::new();
                let _ = reader.read_line(&mut first);
                assert!(first.starts_with("GET /probe HTTP/1.0"), "{first}");
                let mut line = String::new();
                while reader.read_line(&mut line).is_ok_and(|n| n > 0) && line != "\r\n" {
                    line.clear();
                }
                let _ = stream.write_all(answer.as_bytes());
            }
        });
        addr
    }

    #[test]
    fn http_checks_pass_on_2xx_only() {
        let wait = Duration::from_secs(2);
        let addr = http_server(vec![
            "HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n",
            "HTTP/1.1 503 Service Unavailable\r\n\r\n",
            "SSH-2.0-nope\r\n",
        ]);
        let ok = http_get(&addr, "/probe", wait).unwrap();
        assert!(ok.contains("answers 200"), "{ok}");
        let e = http_get(&addr, "/probe", wait).unwrap_err().to_string();
        assert!(e.contains("answers 503"), "{e}");
        let e = http_get(&addr, "/probe", wait).unwrap_err().to_string();
        assert!(e.contains("did not answer HTTP"), "{e}");
        // Nothing listens there any more.
        let closed = {
            let l = TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().to_string()
        };
        assert!(http_get(&closed, "/", wait).is_err());
        assert!(http_get("no-port", "/", wait).is_err());
        assert!(http_get(&addr, "no-slash", wait).is_err());
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn bus_checks_see_the_router_and_liveliness_tokens() {
        let endpoint = corral_bus::free_tcp_endpoint().unwrap();
        let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
            .await
            .unwrap();
        let client = BusConfig::client(vec![endpoint.clone()]);
        let roles = Bus::open(&client).await.unwrap();
        let _archiver = roles.alive(keys::ALIVE_ARCHIVER).await.unwrap();
        let _worker = roles.alive(&keys::alive_worker("w1")).await.unwrap();
        let wait = Duration::from_secs(3);
        let alive = |key: String| Probe::Alive {
            what: key.clone(),
            key,
        };

        let ok = probe_within(client.clone(), Probe::Router, wait)
            .await
            .unwrap();
        assert!(ok.contains(&endpoint), "{ok}");
        probe_within(client.clone(), alive(keys::ALIVE_ARCHIVER.into()), wait)
            .await
            .unwrap();
        probe_within(client.clone(), alive(keys::alive_worker("w1")), wait)
            .await
            .unwrap();
        // A worker that is not there, and no coordinator at all.
        let short = Duration::from_secs(1);
        let e = probe_within(client.clone(), alive(keys::alive_worker("w2")), short)
            .await
            .unwrap_err()
            .to_string();
        assert!(e.contains("not on the bus"), "{e}");
        let e = probe_within(client.clone(), Probe::Coordinator, short)
            .await
            .unwrap_err()
            .to_string();
        assert!(e.contains("coordinator"), "{e}");
        roles.close().await;
        router.close().await;

        // No router at all: the check gives up at its deadline instead of waiting forever.
        let nowhere = BusConfig::client(vec![corral_bus::free_tcp_endpoint().unwrap()]);
        let started = std::time::Instant::now();
        let e = probe_within(nowhere, Probe::Router, short)
            .await
            .unwrap_err()
            .to_string();
        assert!(e.contains("no answer within 1 s"), "{e}");
        assert!(started.elapsed() < Duration::from_secs(5));
    }
}
