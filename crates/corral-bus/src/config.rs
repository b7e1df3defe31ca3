//! Zenoh session configuration, resolved from corral's own small config.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::BusError;
use crate::security::{TlsConfig, access_control};

/// Zenoh's three modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Talks to peers directly and through routers.
    #[default]
    Peer,
    /// Talks only through the router it connects to.
    Client,
    /// Routes for others: the rendezvous point of a deployment.
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// How a role joins the bus. Endpoints are explicit; multicast scouting is off unless asked.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct BusConfig {
    /// Zenoh mode.
    pub mode: Mode,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to, e.g. `tcp/router.example:7447`.
    pub connect: Vec<String>,
    /// Multicast scouting (UDP 224.0.0.224:7446). Off by default: discovery stays explicit.
    pub multicast_scouting: bool,
    /// A full Zenoh JSON5 configuration file (TLS, access control, …). The fields above are
    /// applied on top of it.
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS: this role's certificate and the authority's (use `tls/…` endpoints).
    pub tls: Option<TlsConfig>,
    /// Routers only: enforce corral's access-control policy for these operator ids (every
    /// link must then present a certificate: see [`crate::security`]). `None`: no filtering.
    pub access_control: Option<Vec<String>>,
}

impl BusConfig {
    /// A client connecting to the given endpoints.
    pub fn client(connect: Vec<String>) -> BusConfig {
        BusConfig {
            mode: Mode::Client,
            connect,
            ..BusConfig::default()
        }
    }

    /// A router listening on the given endpoints.
    pub fn router(listen: Vec<String>) -> BusConfig {
        BusConfig {
            mode: Mode::Router,
            listen,
            ..BusConfig::default()
        }
    }

    /// Builds the Zenoh configuration.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, BusError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| BusError::Config {
                what: format!("file {}", path.display()),
                detail: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| BusError::Config {
                    what: format!("{key} = {value}"),
                    detail: e.to_string(),
                })
        };
        set(&mut config, "mode", json_string(self.mode.as_str()))?;
        if !self.listen.is_empty() || self.mode != Mode::Client {
            // An empty listen list for a peer means "listen nowhere": peers reach it through the
            // router. Routers always get the list they are given.
            set(&mut config, "listen/endpoints", json_list(&self.listen))?;
        }
        set(&mut config, "connect/endpoints", json_list(&self.connect))?;
        set(
            &mut config,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        // corral's processes are long-lived: keep retrying the router instead of giving up, so
        // roles can start in any order.
        set(&mut config, "connect/timeout_ms", "-1".to_string())?;
        set(&mut config, "connect/exit_on_failure", "false".to_string())?;
        if let Some(tls) = &self.tls {
            // Routers and peers accept links too, and then demand a certificate (mTLS).
            for (key, value) in tls.zenoh_settings(self.mode != Mode::Client)? {
                set(&mut config, &key, value.to_string())?;
            }
        }
        if let Some(operators) = &self.access_control {
            if self.mode != Mode::Router {
                return Err(BusError::Config {
                    what: "access_control".into(),
                    detail: "only a router enforces access control".into(),
                });
            }
            if self.tls.is_none() {
                return Err(BusError::Config {
                    what: "access_control".into(),
                    detail: "access control matches links by their certificate: set tls too".into(),
                });
            }
            if let Some(plain) = self.listen.iter().find(|e| !e.starts_with("tls/")) {
                return Err(BusError::Config {
                    what: "access_control".into(),
                    detail: format!(
                        "listen endpoint `{plain}` is not tls/…: a link without a certificate \
                         would bypass the identities access control relies on"
                    ),
                });
            }
            set(
                &mut config,
                "access_control",
                access_control(operators)?.to_string(),
            )?;
        }
        Ok(config)
    }
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::Array(
        items
            .iter()
            .map(|s| serde_json::Value::String(s.clone()))
            .collect(),
    )
    .to_string()
}

/// A free TCP endpoint on loopback, e.g. `tcp/127.0.0.1:40123`: binds port 0, reads the port the
/// kernel chose, and releases it for Zenoh to bind.
pub fn free_tcp_endpoint() -> std::io::Result<String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    let port = listener.local_addr()?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explicit_endpoints_and_no_multicast() {
        let cfg = BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]);
        let z = cfg.to_zenoh().unwrap();
        let text = format!("{z}");
        assert!(text.contains("127.0.0.1:7447"), "{text}");
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(z.get_json("mode").unwrap(), "\"client\"");
    }

    #[test]
    fn bad_endpoint_is_a_config_error() {
        let cfg = BusConfig::client(vec!["not an endpoint".into()]);
        assert!(matches!(cfg.to_zenoh(), Err(BusError::Config { .. })));
    }
}
