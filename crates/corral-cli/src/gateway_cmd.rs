//! `corral gateway`: the web teleop page and its WebSocket bridge to the bus.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use corral_bus::BusConfig;
use corral_teleop::input::Mapping;

use crate::config::{DEFAULT_ROUTER, FileConfig};

#[derive(Debug, Args)]
pub struct GatewayArgs {
    /// Address the page is served on (HTTP). Operators on other machines open
    /// http://THIS-HOST:PORT/, so listen on 0.0.0.0 (or this host's address) for them.
    #[arg(long, default_value = "127.0.0.1:8090")]
    pub listen: SocketAddr,
    /// Zenoh endpoint of the router, e.g. tcp/10.0.0.5:7447 (repeatable). Default: the
    /// config file's [bus], else tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// A full Zenoh JSON5 config file (TLS, access control); `--connect` applies on top.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS to the router: the directory of certificates (see `corral router --help`).
    #[arg(long)]
    pub tls_dir: Option<PathBuf>,
    /// The gateway's identity under --tls-dir. Default: gateway.
    #[arg(long, default_value = "gateway")]
    pub identity: String,
    /// Key and gamepad bindings (TOML, the layout of config/teleop.toml). Default: the
    /// built-in bindings.
    #[arg(long)]
    pub mapping: Option<PathBuf>,
    /// Start the next episode as soon as one ends, instead of waiting for the operator.
    #[arg(long)]
    pub auto_start: bool,
    /// Round trips above this many milliseconds (median of the last few) show a warning.
    #[arg(long, default_value_t = 100)]
    pub latency_warning_ms: u64,
    /// Browser tabs driving at once.
    #[arg(long, default_value_t = 64)]
    pub max_connections: usize,
    /// Allow a plain tcp/ router endpoint beyond loopback (see `corral router --help`): links
    /// that are neither authenticated nor encrypted.
    #[arg(long, env = "CORRAL_INSECURE", value_parser = clap::builder::BoolishValueParser::new())]
    pub insecure: bool,
}

/// The gateway's config from the flags and the config file.
pub fn config(
    args: &GatewayArgs,
    file: &FileConfig,
) -> anyhow::Result<corral_gateway::GatewayConfig> {
    let mut bus = file
        .bus
        .clone()
        .unwrap_or_else(|| BusConfig::client(vec![DEFAULT_ROUTER.to_string()]));
    if !args.connect.is_empty() {
        bus.connect = args.connect.clone();
    }
    if args.zenoh_config.is_some() {
        bus.zenoh_config = args.zenoh_config.clone();
    }
    if let Some(dir) = &args.tls_dir {
        bus.tls = Some(corral_bus::TlsConfig {
            dir: dir.clone(),
            identity: args.identity.clone(),
        });
    } else if let Some(tls) = &mut bus.tls {
        tls.dir = file.resolve(&tls.dir);
        if tls.identity.is_empty() {
            tls.identity = args.identity.clone();
        }
    }
    // The gateway's own session never listens: each driver connects to the router.
    bus.listen.clear();
    if args.insecure {
        bus.insecure = true;
    }
    bus.to_zenoh()
        .context("while resolving the bus configuration (--connect, --zenoh-config)")?;
    let mapping = match &args.mapping {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("while reading the mapping {}", path.display()))?;
            // Layered over the built-in bindings: the file replaces entries one by one.
            Mapping::builtin().overlay(&text, &path.display().to_string())?
        }
        None => Mapping::builtin(),
    };
    let mut cfg = corral_gateway::GatewayConfig::new(bus, mapping);
    cfg.auto_start = args.auto_start;
    cfg.latency_warning = Duration::from_millis(args.latency_warning_ms);
    if args.max_connections == 0 {
        anyhow::bail!("--max-connections must be at least 1");
    }
    cfg.max_connections = args.max_connections;
    Ok(cfg)
}

pub async fn run(args: GatewayArgs, file: &FileConfig) -> anyhow::Result<()> {
    let cfg = config(&args, file)?;
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("while listening on {} (--listen)", args.listen))?;
    let addr = listener
        .local_addr()
        .context("while reading the bound address")?;
    eprintln!(
        "corral gateway: teleop page at http://{addr}/ (bus: {}); Ctrl-C stops it",
        cfg.bus.connect.join(", ")
    );
    if addr.ip().is_loopback() {
        eprintln!(
            "  only this machine can open it; for operators elsewhere: --listen 0.0.0.0:{}",
            addr.port()
        );
    }
    corral_gateway::serve(listener, cfg, crate::shutdown_signal())
        .await
        .context("gateway")
}
