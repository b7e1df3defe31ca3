//! `corral bots`: several scripted operators in one process, each with its own bus session and
//! the spread of profiles `corral up` uses (better/gentle, okay/aggressive, worse/nominal, then
//! again). For a container of scripted operators (compose's `bots` service) and load tests;
//! `corral teleop --bot` is the same operator, one per process.

use std::time::Duration;

use anyhow::bail;
use clap::Args;
use tokio_util::sync::CancellationToken;

use crate::config::{self, FileConfig};
use crate::role_args::BusArgs;

#[derive(Debug, Args)]
pub struct BotsArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// A scripted operator as ID=TOKEN: repeatable or comma-separated, or the same list in
    /// CORRAL_BOTS (`alice=change-me-alice,bob=change-me-bob`). The i-th operator drives with
    /// the i-th profile of `corral up`.
    #[arg(
        long = "operator",
        value_name = "ID=TOKEN",
        env = "CORRAL_BOTS",
        value_delimiter = ',',
        hide_env_values = true,
        required = true
    )]
    pub operators: Vec<String>,
    /// Each operator stops after this many episodes. Default: when the coordinator has no
    /// more work.
    #[arg(long)]
    pub episodes: Option<u32>,
    /// How long each operator keeps asking for work while none is available, seconds.
    #[arg(long, default_value_t = 120)]
    pub join_timeout_s: u64,
}

/// `ID=TOKEN` items: ids valid in key expressions and unique, tokens non-empty.
pub fn parse_operators(items: &[String]) -> anyhow::Result<Vec<(String, String)>> {
    let mut out: Vec<(String, String)> = Vec::new();
    for item in items.iter().map(|s| s.trim()).filter(|s| !s.is_empty()) {
        let Some((id, token)) = item.split_once('=') else {
            bail!("operator `{}` is not ID=TOKEN", printable_id(item));
        };
        let id = id.trim();
        if !corral_bus::keys::is_valid_id(id) {
            bail!(
                "operator id `{}` must be 1-128 letters, digits, `-`, `_` or `.`",
                printable_id(id)
            );
        }
        if token.is_empty() {
            bail!("operator `{id}` has an empty token");
        }
        if out.iter().any(|(other, _)| other == id) {
            bail!("operator `{id}` is given twice");
        }
        out.push((id.to_string(), token.to_string()));
    }
    if out.is_empty() {
        bail!("no operator given: --operator ID=TOKEN or CORRAL_BOTS");
    }
    Ok(out)
}

/// An id for an error message: never the token (everything after `=` is dropped), no control
/// characters.
fn printable_id(s: &str) -> String {
    s.split('=')
        .next()
        .unwrap_or("")
        .chars()
        .take(64)
        .map(|c| if c.is_control() { '?' } else { c })
        .collect()
}

pub async fn run(args: BotsArgs, file: &FileConfig) -> anyhow::Result<()> {
    let operators = parse_operators(&args.operators)?;
    if args.join_timeout_s == 0 || args.join_timeout_s > 86_400 {
        bail!(
            "--join-timeout-s must be within 1..=86400, got {}",
            args.join_timeout_s
        );
    }
    // The identity defaults per operator below; the first operator's stands in for the check.
    let first = operators.first().map_or("", |(id, _)| id.as_str());
    let bus = config::bus_as(&args.bus, file, config::client_default(), first)?;
    let stop = CancellationToken::new();
    {
        let stop = stop.clone();
        tokio::spawn(async move {
            crate::shutdown_signal().await;
            stop.cancel();
        });
    }
    eprintln!(
        "corral bots: {} scripted operators ({}) via {}",
        operators.len(),
        operators
            .iter()
            .map(|(id, _)| id.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        bus.connect.join(", ")
    );
    let mut tasks = Vec::new();
    for (i, (id, token)) in operators.iter().enumerate() {
        // Under TLS each operator presents its own certificate (the router confines it to its
        // own sessions), unless --identity names one for all.
        let bus = match &bus.tls {
            Some(_) if args.bus.identity.is_none() => {
                config::bus_as(&args.bus, file, config::client_default(), id)?
            }
            _ => bus.clone(),
        };
        let mut cfg = corral_bot::BotConfig::new(id, token, bus);
        cfg.profile = corral_stack::profile_for(i);
        cfg.seed = i as u64 + 1;
        cfg.episodes = args.episodes;
        cfg.join_timeout = Duration::from_secs(args.join_timeout_s);
        let stop = stop.clone();
        let id = id.clone();
        tasks.push((
            id,
            tokio::spawn(corral_bot::run_bot(cfg, stop.cancelled_owned())),
        ));
    }
    let mut failures = Vec::new();
    for (id, task) in tasks {
        match task.await {
            Ok(Ok(report)) => println!("{}", crate::up::bot_line(&report)),
            Ok(Err(e)) => failures.push(format!("{id}: {e}")),
            Err(e) => failures.push(format!("{id}: the operator's task stopped: {e}")),
        }
    }
    if !failures.is_empty() {
        bail!(
            "{} scripted operator(s) failed: {}",
            failures.len(),
            failures.join("; ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        bots: BotsArgs,
    }

    #[test]
    fn operators_parse_from_id_token_pairs() {
        let got = parse_operators(&[
            "alice=change-me-alice".into(),
            " bob=tok=with=equals ".into(),
            String::new(),
        ])
        .unwrap();
        assert_eq!(
            got,
            vec![
                ("alice".to_string(), "change-me-alice".to_string()),
                ("bob".to_string(), "tok=with=equals".to_string()),
            ]
        );
        for bad in ["alice", "a/b=t", "=t", "carol=", ""] {
            assert!(parse_operators(&[bad.to_string()]).is_err(), "{bad}");
        }
        let e = parse_operators(&["a=1".into(), "a=2".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("twice"), "{e}");
        // The token never shows up in an error.
        let e = parse_operators(&["bad id=secret".into()])
            .unwrap_err()
            .to_string();
        assert!(!e.contains("secret"), "{e}");
    }

    #[test]
    fn the_list_comes_from_flags_comma_separated_or_repeated() {
        let cli = Cli::try_parse_from([
            "bots",
            "--operator",
            "alice=a,bob=b",
            "--operator",
            "carol=c",
            "--episodes",
            "2",
        ])
        .unwrap();
        let ops = parse_operators(&cli.bots.operators).unwrap();
        assert_eq!(
            ops.iter().map(|(i, _)| i.as_str()).collect::<Vec<_>>(),
            ["alice", "bob", "carol"]
        );
        assert_eq!(cli.bots.episodes, Some(2));
    }
}
