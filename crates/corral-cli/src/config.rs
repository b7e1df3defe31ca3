//! The config file and the resolution of arguments + file into each role's validated config.
//! Precedence: command-line flag, then config file, then built-in default.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use corral_bus::{BusConfig, Mode};
use corral_coordinator::{
    CoordinatorConfig, LimitsConfig, OperatorEntry, Plan, PlanFile, SimplePlan,
};
use serde::Deserialize;

use crate::role_args::{
    ArchiverArgs, BusArgs, CoordinatorArgs, RouterArgs, TeleopArgs, WorkerArgs,
};

/// Where roles connect when nothing says otherwise.
pub const DEFAULT_ROUTER: &str = "tcp/127.0.0.1:7447";
/// Where the router listens when nothing says otherwise: this machine only. Listening beyond
/// it over plain tcp/ needs `--insecure`; over tls/, certificates.
pub const DEFAULT_ROUTER_LISTEN: &str = "tcp/127.0.0.1:7447";

/// The whole config file; every section is optional.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FileConfig {
    pub bus: Option<BusConfig>,
    pub coordinator: CoordinatorSection,
    pub worker: WorkerSection,
    pub archiver: ArchiverSection,
    pub teleop: TeleopSection,
    /// Directory of the file, against which relative paths in it are resolved.
    #[serde(skip)]
    pub dir: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoordinatorSection {
    pub episodes_per_session: Option<u32>,
    pub lockstep: Option<bool>,
    pub operators: Vec<OperatorEntry>,
    /// The operator registry file managed by `corral operators` (relative to this config
    /// file); the coordinator reloads it while running. Its operators join `operators`.
    pub registry: Option<PathBuf>,
    /// The simple inline plan (`[[coordinator.plan.tasks]]`: committed episodes, no diversity
    /// rules).
    pub plan: Option<SimplePlan>,
    /// A plan file (see `config/plan.toml`), relative to this config file.
    pub plan_file: Option<PathBuf>,
    /// SQLite file of the coordinator's durable state, relative to this config file. Default:
    /// in memory (counts are lost when the coordinator stops).
    pub state_path: Option<PathBuf>,
    /// Address of the read-only status dashboard, e.g. `127.0.0.1:8080`. Default: none.
    pub dashboard: Option<SocketAddr>,
    /// Session limits.
    pub limits: Option<LimitsConfig>,
    /// The grant-signing key file (relative to this file). Default: `coordinator.key` beside
    /// the state database.
    pub key_path: Option<PathBuf>,
    /// The archiver key whose receipts count (64 hex digits, or a file relative to this
    /// file). Default: trusted on first use.
    pub archiver_key: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkerSection {
    pub id: Option<String>,
    pub capacity: Option<u32>,
    /// Parent directory of the worker spools (relative to this file); each worker spools in
    /// `<spool_dir>/<worker id>`. Default: `worker-spool` next to this file, or in the current
    /// directory without a config file.
    pub spool_dir: Option<PathBuf>,
    /// Most bytes of episodes one worker's spool holds.
    pub spool_max_bytes: Option<u64>,
    /// Most episodes one worker's spool holds.
    pub spool_max_episodes: Option<u32>,
    /// How long one commit attempt may wait for the archiver, seconds.
    pub commit_timeout_s: Option<f64>,
    /// The coordinator key whose grants this worker obeys (64 hex digits, or a file relative
    /// to this file). Default: trusted on first use and pinned in the spool.
    pub coordinator_key: Option<String>,
    /// Seconds an operator's presence may be gone before its session is closed.
    pub abandon_grace_s: Option<f64>,
    /// The worker's signing key file (relative to this file). Default: `worker.key` in the
    /// spool directory.
    pub key_path: Option<PathBuf>,
}

/// Parent of the worker spools when the config file names none.
pub const DEFAULT_SPOOL_DIR: &str = "worker-spool";

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArchiverSection {
    pub out: Option<PathBuf>,
    pub shard_max_bytes: Option<u64>,
    /// Thresholds of the validation gate; unset keys keep their defaults.
    pub validation: Option<corral_dataset::validate::GateConfig>,
    /// The receipt-signing key file (relative to this file). Default: `<out>.archiver.key`.
    pub key_path: Option<PathBuf>,
    /// The coordinator key whose grants make episodes acceptable (64 hex digits, or a file
    /// relative to this file). Default: trusted on first use, pinned beside the archiver's key.
    pub coordinator_key: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeleopSection {
    pub operator: Option<String>,
    pub token: Option<String>,
    pub skill: Option<f64>,
}

impl FileConfig {
    /// Loads the file if one is given; no file means all defaults.
    pub fn load(path: Option<&Path>) -> anyhow::Result<FileConfig> {
        let Some(path) = path else {
            return Ok(FileConfig::default());
        };
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("while reading config file {}", path.display()))?;
        // toml's error names the line and column.
        let mut file: FileConfig =
            toml::from_str(&text).with_context(|| format!("in config file {}", path.display()))?;
        file.dir = path.parent().map(Path::to_path_buf);
        Ok(file)
    }
}

fn parse_mode(s: &str) -> anyhow::Result<Mode> {
    Ok(match s {
        "peer" => Mode::Peer,
        "client" => Mode::Client,
        "router" => Mode::Router,
        other => bail!("unknown zenoh mode `{other}` (peer, client or router)"),
    })
}

/// Flags over file over `default`, for a role whose TLS identity defaults to `identity` (its
/// name, or the operator id; empty: `--identity` is required under TLS).
pub(crate) fn bus_as(
    args: &BusArgs,
    file: &FileConfig,
    default: BusConfig,
    identity: &str,
) -> anyhow::Result<BusConfig> {
    let mut cfg = file.bus.clone().unwrap_or(default);
    if let Some(tls) = &mut cfg.tls {
        tls.dir = file.resolve(&tls.dir);
    }
    if let Some(dir) = &args.tls_dir {
        cfg.tls = Some(corral_bus::TlsConfig {
            dir: dir.clone(),
            identity: String::new(),
        });
    }
    if let Some(tls) = &mut cfg.tls {
        if let Some(id) = &args.identity {
            tls.identity = id.clone();
        } else if tls.identity.is_empty() {
            tls.identity = identity.to_string();
        }
        if tls.identity.is_empty() {
            bail!("TLS is on but this command has no identity: give --identity NAME");
        }
    } else if args.identity.is_some() {
        bail!("--identity names a certificate: give --tls-dir too");
    }
    if let Some(mode) = &args.mode {
        cfg.mode = parse_mode(mode)?;
    }
    if !args.connect.is_empty() {
        cfg.connect = args.connect.clone();
    }
    if !args.listen.is_empty() {
        cfg.listen = args.listen.clone();
    }
    if args.multicast_scouting {
        cfg.multicast_scouting = true;
    }
    if args.zenoh_config.is_some() {
        cfg.zenoh_config = args.zenoh_config.clone();
    }
    if args.insecure {
        cfg.insecure = true;
    }
    // Catch a bad endpoint or file now, with the flag's name in the message.
    cfg.to_zenoh()
        .context("while resolving the bus configuration")?;
    Ok(cfg)
}

pub(crate) fn client_default() -> BusConfig {
    BusConfig::client(vec![DEFAULT_ROUTER.to_string()])
}

pub fn router_bus(args: &RouterArgs, file: &FileConfig) -> anyhow::Result<BusConfig> {
    let mut cfg = bus_as(
        &args.bus,
        file,
        BusConfig::router(vec![DEFAULT_ROUTER_LISTEN.into()]),
        "router",
    )?;
    cfg.mode = Mode::Router;
    // A shared `[bus]` written for the other roles (mode client or peer) says where *they*
    // find the router: the router must not dial that itself. Its own mesh links come from
    // --connect, or from a `[bus]` whose mode is router.
    if args.bus.connect.is_empty() && file.bus.as_ref().is_some_and(|b| b.mode != Mode::Router) {
        cfg.connect.clear();
    }
    if cfg.listen.is_empty() {
        cfg.listen = vec![DEFAULT_ROUTER_LISTEN.into()];
    }
    if args.access_control || !args.acl_operators.is_empty() || !args.acl_workers.is_empty() {
        let mut operators: Vec<String> = file
            .coordinator
            .operators
            .iter()
            .map(|o| o.id.clone())
            .collect();
        // The registry file's operators as it stands now; one added later needs a router
        // restart (or --acl-operator) to get its allow-list.
        if let Some(path) = file.registry_path() {
            let registry = corral_coordinator::RegistryFile::load(&path)?;
            operators.extend(
                registry
                    .operators()
                    .iter()
                    .filter(|o| !o.revoked)
                    .map(|o| o.id.clone()),
            );
        }
        operators.extend(args.acl_operators.iter().cloned());
        if operators.is_empty() {
            bail!(
                "--access-control admits no operator: the config file's registry is empty and \
                 no --acl-operator was given"
            );
        }
        if args.acl_workers.is_empty() {
            bail!(
                "--access-control admits no worker: give --acl-worker ID for each worker (it \
                 presents the certificate worker-ID)"
            );
        }
        cfg.access_control = Some(corral_bus::Identities {
            operators,
            workers: args.acl_workers.clone(),
        });
        cfg.to_zenoh()
            .context("while configuring the router's access control")?;
    }
    Ok(cfg)
}

impl FileConfig {
    /// The `[coordinator] registry` file, resolved against this file's directory.
    pub(crate) fn registry_path(&self) -> Option<PathBuf> {
        self.coordinator
            .registry
            .as_deref()
            .map(|p| self.resolve(p))
    }

    /// `path` as written in the file: relative paths are relative to the file.
    pub(crate) fn resolve(&self, path: &Path) -> PathBuf {
        match &self.dir {
            Some(dir) if path.is_relative() => dir.join(path),
            _ => path.to_path_buf(),
        }
    }
}

pub fn coordinator(args: &CoordinatorArgs, file: &FileConfig) -> anyhow::Result<CoordinatorConfig> {
    let c = &file.coordinator;
    let plan = match (&c.plan_file, &c.plan) {
        (Some(path), None) => Plan::load(&file.resolve(path))?,
        (None, Some(inline)) => {
            let plan = Plan::from(inline.clone());
            plan.check_simulator()?;
            plan
        }
        (Some(_), Some(_)) => {
            bail!("give the coordinator either plan_file or [[coordinator.plan.tasks]], not both")
        }
        (None, None) => bail!(
            "the coordinator needs a plan: set [coordinator] plan_file = \"plan.toml\" (see config/plan.toml)"
        ),
    };
    let mut cfg = CoordinatorConfig::new(
        bus_as(&args.bus, file, client_default(), "coordinator")?,
        c.operators.clone(),
        plan,
    );
    cfg.episodes_per_session = c.episodes_per_session.unwrap_or(10);
    cfg.lockstep = args.lockstep || c.lockstep.unwrap_or(false);
    cfg.limits = c.limits.unwrap_or_default();
    cfg.state_path = c.state_path.as_deref().map(|p| file.resolve(p));
    cfg.registry_path = file.registry_path();
    cfg.dashboard = c.dashboard;
    cfg.key_path = args
        .key
        .clone()
        .or_else(|| c.key_path.as_deref().map(|p| file.resolve(p)));
    cfg.archiver_trust = match args.archiver_key.as_deref().or(c.archiver_key.as_deref()) {
        Some(text) => corral_coordinator::ArchiverTrust::Pinned(public_key(text, file)?),
        None => corral_coordinator::ArchiverTrust::FirstUse {
            pin_file: cfg.key_file().map(|k| k.with_file_name("archiver.pub")),
        },
    };
    cfg.validate()?;
    Ok(cfg)
}

/// A public key given as 64 hex digits or as a key file (relative to the config file).
fn public_key(text: &str, file: &FileConfig) -> anyhow::Result<corral_wire::auth::Key32> {
    if let Some(key) = corral_wire::auth::parse_key(text) {
        return Ok(key);
    }
    let path = file.resolve(Path::new(text));
    Ok(corral_bus::keyfile::parse_key_or_file(
        &path.display().to_string(),
    )?)
}

pub fn worker(args: &WorkerArgs, file: &FileConfig) -> anyhow::Result<corral_worker::WorkerConfig> {
    let id = match args.id.clone().or_else(|| file.worker.id.clone()) {
        Some(id) => id,
        None => host_name().context("no --id given and the host name is unknown")?,
    };
    // The id is checked by the worker; one that is not a plain name must not become a path
    // or a certificate's name.
    if !corral_bus::keys::is_valid_id(&id) {
        bail!("worker id `{id}` must be 1-128 letters, digits, `-`, `_` or `.`");
    }
    // Under TLS each worker presents its own certificate, `worker-<id>`.
    let identity = corral_bus::security::worker_identity(&id);
    let mut cfg = corral_worker::WorkerConfig::new(
        &id,
        bus_as(&args.bus, file, client_default(), &identity)?,
    );
    if let Some(c) = args.capacity.or(file.worker.capacity) {
        cfg.capacity = c;
    }
    let w = &file.worker;
    let spool_root = file.resolve(
        w.spool_dir
            .as_deref()
            .unwrap_or(Path::new(DEFAULT_SPOOL_DIR)),
    );
    cfg.spool.dir = Some(spool_root.join(&id));
    if let Some(max) = w.spool_max_bytes {
        if max == 0 {
            bail!("[worker] spool_max_bytes must be at least 1");
        }
        cfg.spool.max_bytes = max;
    }
    if let Some(max) = w.spool_max_episodes {
        if max == 0 {
            bail!("[worker] spool_max_episodes must be at least 1");
        }
        cfg.spool.max_episodes = max;
    }
    if let Some(t) = w.commit_timeout_s {
        if !(t.is_finite() && t > 0.0 && t <= 3600.0) {
            bail!("[worker] commit_timeout_s must be within (0, 3600], got {t}");
        }
        cfg.commit_timeout = std::time::Duration::from_secs_f64(t);
    }
    if let Some(text) = args
        .coordinator_key
        .as_deref()
        .or(w.coordinator_key.as_deref())
    {
        cfg.coordinator_trust = corral_worker::CoordinatorTrust::Pinned(public_key(text, file)?);
    }
    if let Some(g) = w.abandon_grace_s {
        if !(1.0..=86_400.0).contains(&g) {
            bail!("[worker] abandon_grace_s must be within [1, 86400], got {g}");
        }
        cfg.abandon_grace = std::time::Duration::from_secs_f64(g);
    }
    cfg.key_path = args
        .key
        .clone()
        .or_else(|| w.key_path.as_deref().map(|p| file.resolve(p)));
    Ok(cfg)
}

pub fn archiver(
    args: &ArchiverArgs,
    file: &FileConfig,
) -> anyhow::Result<corral_archiver::ArchiverConfig> {
    let out = args
        .out
        .clone()
        .or_else(|| file.archiver.out.clone())
        .unwrap_or_else(|| PathBuf::from("data"));
    let mut cfg = corral_archiver::ArchiverConfig::new(
        bus_as(&args.bus, file, client_default(), "archiver")?,
        out,
    );
    if let Some(max) = file.archiver.shard_max_bytes {
        cfg.writer.shard_max_bytes = max;
    }
    cfg.gate = gate_config(file)?;
    cfg.key_path = args
        .key
        .clone()
        .or_else(|| file.archiver.key_path.as_deref().map(|p| file.resolve(p)));
    if let Some(text) = args
        .coordinator_key
        .as_deref()
        .or(file.archiver.coordinator_key.as_deref())
    {
        cfg.coordinator_trust = Some(corral_archiver::CoordinatorTrust::Pinned(public_key(
            text, file,
        )?));
    }
    Ok(cfg)
}

pub fn bot(args: &TeleopArgs, file: &FileConfig) -> anyhow::Result<corral_bot::BotConfig> {
    if !args.bot {
        bail!("only the scripted operator exists so far: pass --bot");
    }
    let t = &file.teleop;
    let Some(operator) = args.operator.clone().or_else(|| t.operator.clone()) else {
        bail!("--operator NAME is required");
    };
    let Some(token) = args.token.clone().or_else(|| t.token.clone()) else {
        bail!("a token is required: --token, CORRAL_TOKEN or [teleop] token");
    };
    let mut cfg = corral_bot::BotConfig::new(
        &operator,
        &token,
        bus_as(&args.bus, file, client_default(), &operator)?,
    );
    cfg.profile = operator_profile(args, t.skill)?;
    cfg.episodes = args.episodes;
    Ok(cfg)
}

/// The scripted operator's profile from `--style`, `--proficiency` (or the older `--skill`,
/// else the file's `skill`), `--reaction-delay` and `--recovery`.
pub fn operator_profile(
    args: &TeleopArgs,
    file_skill: Option<f64>,
) -> anyhow::Result<corral_bot::OperatorProfile> {
    let mut profile = corral_bot::OperatorProfile::expert();
    if let Some(s) = args.skill.or(file_skill) {
        profile.proficiency = corral_bot::Proficiency::from_skill(s)
            .map_err(|_| anyhow::anyhow!("--skill must be within [0, 1], got {s}"))?;
    }
    if let Some(p) = &args.proficiency {
        profile.proficiency = p.parse().context("--proficiency")?;
    }
    if let Some(s) = &args.style {
        profile.style = s.parse().context("--style")?;
    }
    if let Some(d) = args.reaction_delay {
        profile.reaction_delay = d;
    }
    profile.recovery = args.recovery;
    profile.validate().context("--reaction-delay")?;
    Ok(profile)
}

fn host_name() -> Option<String> {
    std::fs::read_to_string("/etc/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| corral_bus::keys::is_valid_id(s))
}

/// The gate's thresholds: `[archiver.validation]` of the config file, else the defaults.
pub fn gate_config(file: &FileConfig) -> anyhow::Result<corral_dataset::validate::GateConfig> {
    let gate = file.archiver.validation.clone().unwrap_or_default();
    gate.check()
        .map_err(|r| anyhow::anyhow!("[archiver.validation]: {r}"))?;
    Ok(gate)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_config_file_parses_and_resolves() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/corral.toml");
        let file = FileConfig::load(Some(&path)).unwrap();
        let args = CoordinatorArgs {
            bus: BusArgs::default(),
            lockstep: false,
            ..Default::default()
        };
        let cfg = coordinator(&args, &file).unwrap();
        assert!(!cfg.plan.rows.is_empty());
        assert_eq!(cfg.plan.count, corral_coordinator::PlanCount::Successes);
        assert!(
            cfg.state_path.as_ref().unwrap().is_absolute()
                || cfg
                    .state_path
                    .as_ref()
                    .unwrap()
                    .starts_with(file.dir.as_ref().unwrap())
        );
        // The shipped hashes are of the shipped example tokens.
        let alice = cfg.operators.iter().find(|o| o.id == "alice").unwrap();
        let hash =
            corral_coordinator::TokenHash::parse(alice.token_hash.as_ref().unwrap()).unwrap();
        assert!(hash.verify("change-me-alice"));
    }

    #[test]
    fn each_worker_spools_in_its_own_directory_under_the_configured_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "[worker]\nspool_dir = \"spools\"\nspool_max_episodes = 3\nspool_max_bytes = 4096\ncommit_timeout_s = 2.5\n",
        )
        .unwrap();
        let file = FileConfig::load(Some(&path)).unwrap();
        let args = |id: &str| WorkerArgs {
            bus: BusArgs::default(),
            id: Some(id.into()),
            capacity: None,
            ..Default::default()
        };
        let w1 = worker(&args("w1"), &file).unwrap();
        let w2 = worker(&args("w2"), &file).unwrap();
        assert_eq!(w1.spool.dir, Some(dir.path().join("spools").join("w1")));
        assert_eq!(w2.spool.dir, Some(dir.path().join("spools").join("w2")));
        assert_eq!((w1.spool.max_episodes, w1.spool.max_bytes), (3, 4096));
        assert_eq!(w1.commit_timeout, std::time::Duration::from_millis(2500));
        let default = worker(&args("w3"), &FileConfig::default()).unwrap();
        assert_eq!(
            default.spool.dir,
            Some(PathBuf::from(DEFAULT_SPOOL_DIR).join("w3"))
        );
        assert!(worker(&args("../up"), &FileConfig::default()).is_err());
        // Without the key, the default is next to the config file too.
        std::fs::write(&path, "[worker]\ncapacity = 2\n").unwrap();
        let file = FileConfig::load(Some(&path)).unwrap();
        assert_eq!(
            worker(&args("w1"), &file).unwrap().spool.dir,
            Some(dir.path().join(DEFAULT_SPOOL_DIR).join("w1"))
        );
        std::fs::write(&path, "[worker]\nspool_max_episodes = 0\n").unwrap();
        let file = FileConfig::load(Some(&path)).unwrap();
        assert!(worker(&args("w1"), &file).is_err());
    }

    #[test]
    fn the_validation_gate_resolves_from_archiver_validation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        let args = ArchiverArgs {
            bus: BusArgs::default(),
            out: None,
            ..Default::default()
        };
        // The shipped file states the defaults.
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/corral.toml");
        let cfg = archiver(&args, &FileConfig::load(Some(&shipped)).unwrap()).unwrap();
        assert_eq!(cfg.gate, corral_dataset::validate::GateConfig::default());
        std::fs::write(
            &path,
            "[archiver.validation]\nmin_steps = 12\nmin_rate_fraction = 0.5\n",
        )
        .unwrap();
        let cfg = archiver(&args, &FileConfig::load(Some(&path)).unwrap()).unwrap();
        assert_eq!((cfg.gate.min_steps, cfg.gate.min_rate_fraction), (12, 0.5));
        assert_eq!(cfg.gate.frozen_max_identical, 25);
        std::fs::write(&path, "[archiver.validation]\nmin_rate_fraction = 2.0\n").unwrap();
        let err = archiver(&args, &FileConfig::load(Some(&path)).unwrap()).unwrap_err();
        assert!(err.to_string().contains("min_rate_fraction"), "{err}");
        std::fs::write(&path, "[archiver.validation]\nmin_stepz = 3\n").unwrap();
        assert!(FileConfig::load(Some(&path)).is_err());
    }

    #[test]
    fn a_router_with_access_control_admits_the_registry_and_keeps_its_own_links() {
        let dir = tempfile::tempdir().unwrap();
        let certs = dir.path().join("certs");
        std::fs::create_dir(&certs).unwrap();
        for f in [
            "ca.pem",
            "router.pem",
            "router-key.pem",
            "worker-w1.pem",
            "worker-w1-key.pem",
        ] {
            std::fs::write(certs.join(f), "").unwrap();
        }
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "[bus]\nmode = \"client\"\nconnect = [\"tls/10.0.0.1:7447\"]\n\
             [bus.tls]\ndir = \"certs\"\n\
             [[coordinator.operators]]\nid = \"alice\"\ntoken = \"a\"\n\
             [[coordinator.operators]]\nid = \"bob\"\ntoken = \"b\"\n",
        )
        .unwrap();
        let file = FileConfig::load(Some(&path)).unwrap();
        let mut args = RouterArgs {
            bus: BusArgs {
                listen: vec!["tls/0.0.0.0:7447".into()],
                ..BusArgs::default()
            },
            access_control: true,
            acl_operators: vec!["dave".into()],
            acl_workers: vec![],
        };
        // Without workers nothing could collect.
        let err = format!("{:#}", router_bus(&args, &file).unwrap_err());
        assert!(err.contains("--acl-worker"), "{err}");
        args.acl_workers = vec!["w1".into(), "w2".into()];
        let cfg = router_bus(&args, &file).unwrap();
        // The shared [bus] tells clients where the router is: the router does not dial it.
        assert!(cfg.connect.is_empty(), "{:?}", cfg.connect);
        let tls = cfg.tls.as_ref().unwrap();
        assert_eq!(
            (tls.dir.as_path(), tls.identity.as_str()),
            (certs.as_path(), "router")
        );
        assert_eq!(
            cfg.access_control,
            Some(corral_bus::Identities {
                operators: vec!["alice".into(), "bob".into(), "dave".into()],
                workers: vec!["w1".into(), "w2".into()],
            })
        );
        // The file's relative tls dir; a worker presents `worker-<id>`.
        let worker_args = WorkerArgs {
            bus: BusArgs::default(),
            id: Some("w1".into()),
            capacity: None,
            ..Default::default()
        };
        let w1 = worker(&worker_args, &file).unwrap();
        assert_eq!(w1.bus.tls.unwrap().identity, "worker-w1");
        assert!(
            bus_as(&BusArgs::default(), &file, client_default(), "").is_err(),
            "no identity"
        );
        // A plain listener beyond loopback needs --insecure, and access control refuses it
        // even then: it would let links without a certificate in.
        args.bus.listen = vec!["tcp/0.0.0.0:7447".into()];
        let err = format!("{:#}", router_bus(&args, &file).unwrap_err());
        assert!(err.contains("--insecure"), "{err}");
        args.bus.insecure = true;
        let err = format!("{:#}", router_bus(&args, &file).unwrap_err());
        assert!(err.contains("not tls/"), "{err}");
    }

    #[test]
    fn plain_tcp_beyond_loopback_needs_insecure() {
        let file = FileConfig::default();
        let to = |endpoint: &str, insecure: bool| BusArgs {
            connect: vec![endpoint.into()],
            insecure,
            ..BusArgs::default()
        };
        let resolve = |args: BusArgs| bus_as(&args, &file, client_default(), "");
        assert!(resolve(to("tcp/127.0.0.1:7447", false)).is_ok());
        let err = resolve(to("tcp/10.0.0.5:7447", false)).unwrap_err();
        assert!(format!("{err:#}").contains("--insecure"), "{err:#}");
        assert!(resolve(to("tcp/10.0.0.5:7447", true)).unwrap().insecure);
        // The router's default stays on this machine.
        let router = RouterArgs {
            bus: BusArgs::default(),
            access_control: false,
            acl_operators: vec![],
            acl_workers: vec![],
        };
        assert_eq!(
            router_bus(&router, &file).unwrap().listen,
            vec![DEFAULT_ROUTER_LISTEN.to_string()]
        );
    }

    #[test]
    fn an_unknown_key_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(&path, "[worker]\ncapacity = 2\ncapacityy = 3\n").unwrap();
        let err = format!("{:#}", FileConfig::load(Some(&path)).unwrap_err());
        assert!(err.contains("capacityy"), "{err}");
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn flags_override_the_file() {
        let file: FileConfig =
            toml::from_str("[bus]\nmode = \"client\"\nconnect = [\"tcp/10.0.0.1:7447\"]\n")
                .unwrap();
        let args = BusArgs {
            connect: vec!["tcp/127.0.0.1:9999".into()],
            ..BusArgs::default()
        };
        let cfg = bus_as(&args, &file, client_default(), "").unwrap();
        assert_eq!(cfg.connect, vec!["tcp/127.0.0.1:9999".to_string()]);
        let bad = BusArgs {
            mode: Some("hub".into()),
            ..BusArgs::default()
        };
        assert!(bus_as(&bad, &file, client_default(), "").is_err());
    }
}
