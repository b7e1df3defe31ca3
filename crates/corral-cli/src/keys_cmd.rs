//! `corral keys show | rotate` (the signing keys of each role, their histories and the
//! coordinator's list of worker keys) and `corral dataset verify` (every episode's provenance,
//! offline).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use corral_dataset::provenance::{Anchors, Origin, VerifyReport, verify_dataset};
use corral_wire::auth::hex;
use corral_wire::provenance::{KeysFile, TrustedKey};

use crate::config::FileConfig;
use crate::role_args::{ArchiverArgs, CoordinatorArgs, WorkerArgs};

/// Whose key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Role {
    /// Signs session grants (`[coordinator] key_path`, default beside the state database).
    Coordinator,
    /// Signs a worker's episode statements (`[worker] key_path`, default in its spool).
    Worker,
    /// Signs commit receipts (`[archiver] key_path`, default `<out>.archiver.key`).
    Archiver,
    /// Signs derivation records of augmented episodes (default `~/.config/corral/site.key`).
    Site,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Coordinator => "coordinator",
            Role::Worker => "worker",
            Role::Archiver => "archiver",
            Role::Site => "site",
        }
    }
}

#[derive(Debug, Subcommand)]
pub enum KeysCommand {
    /// Print a role's public key and its history (current and retired keys with their
    /// windows); `--json` prints the keys file that `dataset verify --coordinator-key` takes.
    Show(KeyArgs),
    /// Retire a role's key for a fresh one: the old key signs the hand-over, keeps its window
    /// in the history, and its secret is deleted. Run it with the role stopped; a worker's
    /// coordinator takes the new key at its next hello, workers and archivers follow a
    /// coordinator's rotation with its next grant.
    Rotate(KeyArgs),
    /// The worker keys the coordinator trusts, with their windows (its `worker-keys.json`).
    Workers {
        /// The coordinator's key file; default from the config file.
        #[arg(long)]
        key: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Args)]
pub struct KeyArgs {
    /// coordinator, worker, archiver or site.
    pub role: Role,
    /// The key file; default: where the role keeps it under the config file (`--config`).
    #[arg(long)]
    pub key: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// The site key's default file: `$CORRAL_SITE_KEY`, else `~/.config/corral/site.key`.
pub fn default_site_key() -> PathBuf {
    if let Some(path) = std::env::var_os("CORRAL_SITE_KEY") {
        return PathBuf::from(path);
    }
    let config = std::env::var_os("XDG_CONFIG_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))
        .unwrap_or_else(|| PathBuf::from("."));
    config.join("corral").join("site.key")
}

fn key_file(role: Role, given: Option<&Path>, file: &FileConfig) -> anyhow::Result<PathBuf> {
    if let Some(path) = given {
        return Ok(path.to_owned());
    }
    Ok(match role {
        Role::Coordinator => crate::config::coordinator(&CoordinatorArgs::default(), file)?
            .key_file()
            .context(
                "the coordinator keeps its state in memory, so it has no key file: give --key",
            )?,
        Role::Worker => crate::config::worker(&WorkerArgs::default(), file)?
            .key_file()
            .context("the worker has a temporary spool, so its key lasts one run: give --key")?,
        Role::Archiver => crate::config::archiver(&ArchiverArgs::default(), file)?.key_file(),
        Role::Site => default_site_key(),
    })
}

pub fn run(command: KeysCommand, file: &FileConfig) -> anyhow::Result<()> {
    match command {
        KeysCommand::Show(args) => {
            let path = key_file(args.role, args.key.as_deref(), file)?;
            let key = corral_bus::keyfile::load_signing_key(&path)
                .with_context(|| format!("while reading the {} key", args.role.name()))?;
            let history = corral_bus::keyfile::load_history(&path, args.role.name(), key.public())?;
            print_history(&path, &history, args.json)
        }
        KeysCommand::Rotate(args) => {
            let path = key_file(args.role, args.key.as_deref(), file)?;
            let (history, rotation) =
                corral_bus::keyfile::rotate_signing_key(&path, args.role.name())
                    .with_context(|| format!("while rotating the {} key", args.role.name()))?;
            eprintln!(
                "rotated the {} key {}: {} retired, {} current; back up {}",
                args.role.name(),
                path.display(),
                hex(&rotation.value.old),
                hex(&rotation.value.new),
                corral_bus::keyfile::history_path(&path).display()
            );
            print_history(&path, &history, args.json)
        }
        KeysCommand::Workers { key, json } => {
            let path = key_file(Role::Coordinator, key.as_deref(), file)?;
            let list = path.with_file_name(corral_coordinator::worker_keys::WORKER_KEYS_FILE);
            let text = std::fs::read_to_string(&list)
                .with_context(|| format!("while reading {}", list.display()))?;
            if json {
                println!("{}", text.trim_end());
                return Ok(());
            }
            let value: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("while reading {}", list.display()))?;
            println!(
                "{:<16} {:<64} {:>20} {:>20}  bound by",
                "worker", "key", "from (ns)", "until (ns)"
            );
            for k in value["keys"].as_array().into_iter().flatten() {
                println!(
                    "{:<16} {:<64} {:>20} {:>20}  {}",
                    k["worker_id"].as_str().unwrap_or("?"),
                    k["key"].as_str().unwrap_or("?"),
                    k["valid_from_ns"],
                    k["valid_until_ns"]
                        .as_u64()
                        .map_or("current".to_string(), |u| u.to_string()),
                    k["bound_by"].as_str().unwrap_or("?")
                );
            }
            Ok(())
        }
    }
}

fn print_history(path: &Path, history: &KeysFile, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(history)?);
        return Ok(());
    }
    println!("{} key {}", history.role, path.display());
    for k in &history.keys {
        println!(
            "  {}  from {}  {}",
            hex(&k.key),
            k.valid_from_ns,
            k.valid_until_ns
                .map_or("current".to_string(), |u| format!("until {u}"))
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// Dataset directory or one shard file.
    pub path: PathBuf,
    /// A coordinator key to trust (repeatable; one per site): 64 hex digits, a file holding
    /// them (`corral coordinator --print-key`), or a keys file (`corral keys show coordinator
    /// --json`, which carries retired keys with their windows). Without one, signatures and
    /// tags are checked but the grants' signers are not anchored, and the report says so.
    #[arg(long = "coordinator-key")]
    pub coordinator_keys: Vec<String>,
    /// A site key to trust for derivation records of augmented episodes (repeatable; same
    /// forms; `corral keys show site`).
    #[arg(long = "site-key")]
    pub site_keys: Vec<String>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Reads a key given as hex, a public key file or a keys file.
fn trusted_keys(text: &str) -> anyhow::Result<Vec<TrustedKey>> {
    if let Some(key) = corral_wire::auth::parse_key(text) {
        return Ok(vec![TrustedKey::always(key)]);
    }
    let body = std::fs::read_to_string(text)
        .with_context(|| format!("`{text}` is neither 64 hex digits nor a readable file"))?;
    if let Some(key) = corral_wire::auth::parse_key(&body) {
        return Ok(vec![TrustedKey::always(key)]);
    }
    let file: KeysFile = serde_json::from_str(&body).with_context(|| {
        format!("{text} is neither 64 hex digits nor a keys file (`corral keys show --json`)")
    })?;
    Ok(file.keys)
}

/// `corral dataset verify`.
pub fn verify(args: VerifyArgs) -> anyhow::Result<()> {
    let mut anchors = Anchors::default();
    for text in &args.coordinator_keys {
        anchors.coordinators.extend(trusted_keys(text)?);
    }
    for text in &args.site_keys {
        anchors.sites.extend(trusted_keys(text)?);
    }
    let report = verify_dataset(&args.path, &anchors)
        .with_context(|| format!("while reading {}", args.path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    let failed = report.failed().count();
    if failed > 0 {
        bail!(
            "{failed} of {} episodes fail provenance verification",
            report.episodes.len()
        );
    }
    Ok(())
}

fn print_report(report: &VerifyReport) {
    for e in report.failed() {
        println!("{}  FAILED", e.episode_id);
        for p in &e.problems {
            println!("    {p}");
        }
    }
    let count = |o: Origin| report.episodes.iter().filter(|e| e.origin == o).count();
    println!(
        "{} episodes: {} verified, {} failed ({} collected, {} derived, {} unsigned)",
        report.episodes.len(),
        report.episodes.iter().filter(|e| e.verified()).count(),
        report.failed().count(),
        count(Origin::Collected),
        count(Origin::Derived),
        count(Origin::Unsigned)
    );
    for (key, n) in &report.coordinator_keys {
        println!("  coordinator key {key}: {n} episodes");
    }
    for (key, n) in &report.site_keys {
        println!("  site key {key}: {n} episodes");
    }
    if !report.coordinators_anchored && !report.coordinator_keys.is_empty() {
        println!(
            "WARNING: no --coordinator-key given: the signatures hold, but nothing shows the \
             keys above are your sites' coordinators"
        );
    }
    if !report.sites_anchored && !report.site_keys.is_empty() {
        println!("WARNING: no --site-key given: derivation signers are not anchored");
    }
}
