//! `corral operators add|list|revoke|rotate`: the operator registry file, managed without
//! writing code. The file is `--registry FILE`, else the config file's `[coordinator] registry`
//! (relative to the config file). Tokens are generated here, printed once and stored nowhere;
//! the file keeps their salted hashes ([`corral_coordinator::RegistryFile`]). A running
//! coordinator picks every change up within a second (or at once on SIGHUP).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use corral_coordinator::RegistryFile;

use crate::config::FileConfig;

#[derive(Debug, Args)]
pub struct OperatorsArgs {
    /// The registry file. Default: `[coordinator] registry` of the config file (--config or
    /// CORRAL_CONFIG).
    #[arg(long, global = true, value_name = "FILE")]
    pub registry: Option<PathBuf>,
    #[command(subcommand)]
    pub action: OperatorsAction,
}

#[derive(Debug, Subcommand)]
pub enum OperatorsAction {
    /// Register an operator: a fresh random token is printed once (and stored nowhere); its
    /// salted hash goes into the registry file. The file is created if missing.
    Add {
        /// Operator id (letters, digits, `-`, `_`, `.`); never one the file holds, revoked or not.
        id: String,
        /// Proficiency label copied into every episode, e.g. worse, okay, better.
        #[arg(long, default_value = "")]
        proficiency: String,
    },
    /// Every operator of the registry file: id, proficiency, revoked or not (never hashes).
    List,
    /// Revoke an operator: its next join is refused, its open session ends at the next episode
    /// boundary. The entry stays, so the id is never reused.
    Revoke {
        /// Operator id.
        id: String,
    },
    /// Give an operator a new token (printed once); the old one stops working when the
    /// coordinator reloads the file.
    Rotate {
        /// Operator id.
        id: String,
    },
}

/// Runs the command, writing what it reports (tokens included) to stdout.
pub fn run(args: OperatorsArgs, file: &FileConfig) -> anyhow::Result<()> {
    let path = registry_path(args.registry.as_deref(), file)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    execute(&path, &args.action, file, &mut out)?;
    out.flush().context("while writing to stdout")
}

/// The registry file: the flag's, else the config file's.
fn registry_path(flag: Option<&Path>, file: &FileConfig) -> anyhow::Result<PathBuf> {
    match (flag, file.registry_path()) {
        (Some(p), _) => Ok(p.to_path_buf()),
        (None, Some(p)) => Ok(p),
        (None, None) => bail!(
            "no registry file: give --registry FILE, or set [coordinator] registry = \"operators.toml\" \
             in the config file (--config or CORRAL_CONFIG)"
        ),
    }
}

/// One action on the registry file at `path`, reported to `out`.
pub fn execute(
    path: &Path,
    action: &OperatorsAction,
    file: &FileConfig,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    match action {
        OperatorsAction::Add { id, proficiency } => {
            refuse_inline(id, file)?;
            let token = add(path, id, proficiency)?;
            writeln!(out, "added operator `{id}` to {}", path.display())?;
            print_token(out, id, &token)?;
        }
        OperatorsAction::List => list(path, file, out)?,
        OperatorsAction::Revoke { id } => {
            if revoke(path, id)? {
                writeln!(
                    out,
                    "revoked operator `{id}` in {}: a running coordinator refuses its next join and \
                     closes its open session at the next episode boundary",
                    path.display()
                )?;
            } else {
                writeln!(out, "operator `{id}` was revoked already")?;
            }
        }
        OperatorsAction::Rotate { id } => {
            let token = rotate(path, id)?;
            writeln!(
                out,
                "new token for operator `{id}` in {}; the old one stops working when the \
                 coordinator reloads the file",
                path.display()
            )?;
            print_token(out, id, &token)?;
        }
    }
    Ok(())
}

fn print_token(out: &mut impl Write, id: &str, token: &str) -> std::io::Result<()> {
    writeln!(out, "token: {token}")?;
    writeln!(
        out,
        "This token is not stored anywhere (the registry keeps only its salted hash) and is not \
         shown again: give it to `{id}` now (CORRAL_TOKEN or --token)."
    )
}

/// An id inline in the config file cannot also be in the registry file (the coordinator would
/// refuse to start).
fn refuse_inline(id: &str, file: &FileConfig) -> anyhow::Result<()> {
    if file.coordinator.operators.iter().any(|o| o.id == id) {
        bail!(
            "operator `{id}` is already in the config file's [[coordinator.operators]]; remove it \
             there first (an id may be in only one of them)"
        );
    }
    Ok(())
}

/// Adds `id` to the file (created if missing); returns its token.
pub fn add(path: &Path, id: &str, proficiency: &str) -> anyhow::Result<String> {
    let mut registry = RegistryFile::load_or_empty(path)?;
    let token = registry.add(id, proficiency)?;
    registry.save()?;
    Ok(token)
}

/// Revokes `id`; `false` if it was revoked already (the file is then left as it was).
pub fn revoke(path: &Path, id: &str) -> anyhow::Result<bool> {
    let mut registry = RegistryFile::load(path)?;
    let newly = registry.revoke(id)?;
    if newly {
        registry.save()?;
    }
    Ok(newly)
}

/// Gives `id` a new token; returns it.
pub fn rotate(path: &Path, id: &str) -> anyhow::Result<String> {
    let mut registry = RegistryFile::load(path)?;
    let token = registry.rotate(id)?;
    registry.save()?;
    Ok(token)
}

/// The file's operators as a table (a missing file lists none), and the config file's inline
/// ones, which this command does not manage.
pub fn list(path: &Path, file: &FileConfig, out: &mut impl Write) -> anyhow::Result<()> {
    let registry = RegistryFile::load_or_empty(path)?;
    let ops = registry.operators();
    if ops.is_empty() {
        writeln!(out, "no operators in {}", path.display())?;
    } else {
        let w_id = ops.iter().map(|o| o.id.len()).max().unwrap_or(0).max(2);
        let w_p = ops
            .iter()
            .map(|o| o.proficiency.chars().count())
            .max()
            .unwrap_or(0)
            .max(11);
        writeln!(out, "{:w_id$}  {:w_p$}  STATUS", "ID", "PROFICIENCY")?;
        for o in ops {
            let status = if o.revoked { "revoked" } else { "active" };
            writeln!(out, "{:w_id$}  {:w_p$}  {status}", o.id, o.proficiency)?;
        }
    }
    let inline: Vec<&str> = file
        .coordinator
        .operators
        .iter()
        .map(|o| o.id.as_str())
        .collect();
    if !inline.is_empty() {
        writeln!(
            out,
            "also in the config file's [[coordinator.operators]] (edit it to change them): {}",
            inline.join(", ")
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_to_string(path: &Path, action: OperatorsAction, file: &FileConfig) -> String {
        let mut out = Vec::new();
        execute(path, &action, file, &mut out).unwrap();
        String::from_utf8(out).unwrap()
    }

    fn token_of(output: &str) -> String {
        let line = output.lines().find(|l| l.starts_with("token: ")).unwrap();
        line["token: ".len()..].to_string()
    }

    #[test]
    fn add_list_revoke_rotate_on_a_registry_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("operators.toml");
        let file = FileConfig::default();
        let add = |id: &str, p: &str| OperatorsAction::Add {
            id: id.into(),
            proficiency: p.into(),
        };
        let out = run_to_string(&path, add("alice", "better"), &file);
        assert!(out.contains("not stored anywhere"), "{out}");
        let alice = token_of(&out);
        assert_eq!(alice.len(), 64);
        let bob = token_of(&run_to_string(&path, add("bob", "okay"), &file));
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            !text.contains(&alice) && !text.contains(&bob),
            "tokens are not stored"
        );
        let reg = RegistryFile::load(&path).unwrap();
        assert!(reg.get("alice").unwrap().verify(&alice));
        assert!(reg.get("bob").unwrap().verify(&bob));

        // An existing id is refused.
        let mut sink = Vec::new();
        let err = execute(&path, &add("alice", ""), &file, &mut sink).unwrap_err();
        assert!(format!("{err:#}").contains("exists already"), "{err:#}");

        let out = run_to_string(&path, OperatorsAction::Revoke { id: "bob".into() }, &file);
        assert!(out.contains("revoked operator `bob`"), "{out}");
        let out = run_to_string(&path, OperatorsAction::Revoke { id: "bob".into() }, &file);
        assert!(out.contains("revoked already"), "{out}");
        // A revoked id is never reused, nor rotated.
        let err = execute(&path, &add("bob", ""), &file, &mut sink).unwrap_err();
        assert!(format!("{err:#}").contains("never reused"), "{err:#}");
        let rotate_bob = OperatorsAction::Rotate { id: "bob".into() };
        assert!(execute(&path, &rotate_bob, &file, &mut sink).is_err());

        let out = run_to_string(&path, OperatorsAction::Rotate { id: "alice".into() }, &file);
        let alice2 = token_of(&out);
        assert_ne!(alice, alice2);
        let reg = RegistryFile::load(&path).unwrap();
        let a = reg.get("alice").unwrap();
        assert!(a.verify(&alice2) && !a.verify(&alice));

        let out = run_to_string(&path, OperatorsAction::List, &file);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 3, "{out}");
        assert!(lines[0].starts_with("ID") && lines[0].ends_with("STATUS"));
        assert!(
            lines[1].starts_with("alice")
                && lines[1].contains("better")
                && lines[1].ends_with("active")
        );
        assert!(lines[2].starts_with("bob") && lines[2].ends_with("revoked"));
        assert!(!out.contains("blake3"), "list never shows hashes");
    }

    #[test]
    fn the_registry_comes_from_the_flag_or_the_config_file_and_inline_ids_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("corral.toml");
        std::fs::write(
            &config,
            "[coordinator]\nregistry = \"operators.toml\"\n\
             [[coordinator.operators]]\nid = \"carol\"\ntoken = \"c\"\n",
        )
        .unwrap();
        let file = FileConfig::load(Some(&config)).unwrap();
        let path = registry_path(None, &file).unwrap();
        assert_eq!(path, dir.path().join("operators.toml"));
        assert_eq!(
            registry_path(Some(Path::new("/x/ops.toml")), &file).unwrap(),
            PathBuf::from("/x/ops.toml")
        );
        let err = registry_path(None, &FileConfig::default()).unwrap_err();
        assert!(err.to_string().contains("--registry"), "{err}");
        let mut out = Vec::new();
        let carol = OperatorsAction::Add {
            id: "carol".into(),
            proficiency: String::new(),
        };
        let err = execute(&path, &carol, &file, &mut out).unwrap_err();
        assert!(
            err.to_string().contains("[[coordinator.operators]]"),
            "{err}"
        );
        assert!(!path.exists(), "nothing written");
        let out = run_to_string(&path, OperatorsAction::List, &file);
        assert!(
            out.contains("no operators") && out.contains("carol"),
            "{out}"
        );
    }

    #[test]
    fn the_coordinator_config_takes_the_registry_file_beside_the_inline_operators() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("corral.toml");
        std::fs::write(
            &config,
            "[coordinator]\nregistry = \"operators.toml\"\n\
             [[coordinator.operators]]\nid = \"carol\"\ntoken = \"c\"\n\
             [[coordinator.plan.tasks]]\ntask_id = \"pendulum-swingup\"\nembodiment = \"pendulum\"\n\
             target_episodes = 4\ncontrol_rate_hz = 20.0\n",
        )
        .unwrap();
        let file = FileConfig::load(Some(&config)).unwrap();
        let args = crate::role_args::CoordinatorArgs {
            bus: crate::role_args::BusArgs::default(),
            lockstep: false,
            ..Default::default()
        };
        // The configured file must exist.
        let err = format!(
            "{:#}",
            crate::config::coordinator(&args, &file).unwrap_err()
        );
        assert!(err.contains("operators.toml"), "{err}");
        let path = dir.path().join("operators.toml");
        add(&path, "dave", "okay").unwrap();
        let cfg = crate::config::coordinator(&args, &file).unwrap();
        assert_eq!(cfg.registry_path.as_deref(), Some(path.as_path()));
        // An id in both places is refused.
        std::fs::write(&path, "").unwrap();
        let mut reg = RegistryFile::load(&path).unwrap();
        reg.add("carol", "").unwrap();
        reg.save().unwrap();
        let err = format!(
            "{:#}",
            crate::config::coordinator(&args, &file).unwrap_err()
        );
        assert!(err.contains("carol") && err.contains("both"), "{err}");
    }
}
