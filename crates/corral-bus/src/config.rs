//! Zenoh session configuration, resolved from corral's own small config.

use std::net::IpAddr;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::BusError;
use crate::security::{Identities, TlsConfig, access_control};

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
    /// Routers only: enforce corral's access-control policy for these operators and workers
    /// (every link must then present a certificate: see [`crate::security`]). `None`: no
    /// filtering.
    pub access_control: Option<Identities>,
    /// Allow endpoints other than `tls/` (and `unixsock-stream/`) on addresses beyond loopback
    /// (127.0.0.0/8, ::1, `localhost`): links that are neither authenticated nor encrypted, so
    /// anyone on that network can read and forge every message. Off: such an endpoint is a
    /// configuration error. On: allowed, with a warning when the session opens.
    pub insecure: bool,
    /// Routers with access control only: per operator and link (a client's, the gateway's,
    /// another router's), the router forwards an action only if that operator's previous one
    /// on that link is at least 1/this seconds old; the rest are dropped at the router, so one
    /// client's flood never reaches a worker's link. `None`: [`DEFAULT_ACTION_RATE_HZ`].
    pub max_action_rate_hz: Option<u32>,
}

/// Most actions per second a router with access control forwards per operator and link by
/// default (a 1 ms spacing): twenty times a 50 Hz control rate, and above a lockstep bot's
/// pace at a 1 ms round trip.
pub const DEFAULT_ACTION_RATE_HZ: u32 = 5000;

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
        self.to_zenoh_and_exposed().map(|(config, _)| config)
    }

    /// Builds the Zenoh configuration; also returns the endpoints allowed in the clear beyond
    /// loopback (only ever non-empty with [`BusConfig::insecure`]).
    pub(crate) fn to_zenoh_and_exposed(&self) -> Result<(zenoh::Config, Vec<String>), BusError> {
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
        if let Some(identities) = &self.access_control {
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
                access_control(identities)?.to_string(),
            )?;
            // Zenoh's downsampling keeps its state per link and per rule, and a rule passes a
            // message only if the rule's previous one on that link is at least 1/freq old. One
            // rule per operator: a flood on one operator's action keys is cut on the link it
            // comes from, and operators sharing a link (behind the gateway) never take each
            // other's turn.
            let hz = self.max_action_rate_hz.unwrap_or(DEFAULT_ACTION_RATE_HZ);
            if hz == 0 {
                return Err(BusError::Config {
                    what: "max_action_rate_hz".into(),
                    detail: "must be at least 1".into(),
                });
            }
            let rules: Vec<serde_json::Value> = identities
                .operators
                .iter()
                .map(|op| {
                    serde_json::json!({
                        "key_expr": format!("{}/session/{op}/*/action", crate::keys::ROOT),
                        "freq": f64::from(hz),
                    })
                })
                .collect();
            if !rules.is_empty() {
                set(
                    &mut config,
                    "downsampling",
                    serde_json::json!([{
                        "id": "actions-per-operator-and-link",
                        "flows": ["ingress"],
                        "messages": ["put"],
                        "rules": rules,
                    }])
                    .to_string(),
                )?;
            }
        }
        // What Zenoh will use, whether it came from the fields above or from `zenoh_config`.
        let mut endpoints = Vec::new();
        for key in ["listen/endpoints", "connect/endpoints"] {
            // Fail closed: a value this check cannot read is an error, not a pass.
            let unreadable = |detail: String| BusError::Config {
                what: key.to_string(),
                detail,
            };
            let json = config
                .get_json(key)
                .map_err(|e| unreadable(e.to_string()))?;
            let value: serde_json::Value =
                serde_json::from_str(&json).map_err(|e| unreadable(e.to_string()))?;
            collect_endpoints(&value, self.mode.as_str(), &mut endpoints);
        }
        let exposed: Vec<String> = endpoints
            .into_iter()
            .filter(|e| is_in_the_clear_beyond_loopback(e))
            .collect();
        if !exposed.is_empty() && !self.insecure {
            return Err(BusError::Config {
                what: "endpoints".into(),
                detail: format!(
                    "{} not tls/ and not on loopback: such links are neither authenticated nor \
                     encrypted, so anyone on that network could read and forge every message. \
                     Use tls/… endpoints with certificates (--tls-dir, deploy/tls/gen-certs.sh), \
                     a loopback address, or accept the risk with --insecure ([bus] insecure = \
                     true)",
                    exposed.join(", ")
                ),
            });
        }
        Ok((config, exposed))
    }
}

/// The endpoints of a Zenoh `…/endpoints` value for `mode`: a list, or one list per mode
/// (`{ router: […], peer: […] }`, Zenoh's defaults), of which only `mode`'s applies.
fn collect_endpoints(value: &serde_json::Value, mode: &str, out: &mut Vec<String>) {
    match value {
        serde_json::Value::String(s) => out.push(s.clone()),
        serde_json::Value::Array(items) => {
            items.iter().for_each(|v| collect_endpoints(v, mode, out))
        }
        serde_json::Value::Object(per_mode) => {
            if let Some(v) = per_mode.get(mode) {
                collect_endpoints(v, mode, out);
            }
        }
        _ => {}
    }
}

/// Whether a Zenoh endpoint (`proto/address[?metadata][#config]`) carries traffic unprotected
/// beyond this machine: any protocol but `tls` (authenticated, encrypted) and `unixsock-stream`
/// (local by nature), on an address that is not loopback. `0.0.0.0` and `[::]` listen on every
/// interface; a host name other than `localhost` may resolve anywhere.
pub(crate) fn is_in_the_clear_beyond_loopback(endpoint: &str) -> bool {
    let Some((protocol, rest)) = endpoint.split_once('/') else {
        // Not an endpoint: Zenoh rejects it with its own message.
        return false;
    };
    if matches!(protocol, "tls" | "unixsock-stream") {
        return false;
    }
    let address = rest.split(['?', '#']).next().unwrap_or(rest);
    !is_loopback(address)
}

/// Whether `host:port` or `[v6]:port` names this machine only.
fn is_loopback(address: &str) -> bool {
    let host = match address.strip_prefix('[') {
        Some(v6) => v6.split(']').next().unwrap_or(v6),
        None => address.rsplit_once(':').map_or(address, |(host, _)| host),
    };
    host.eq_ignore_ascii_case("localhost")
        || host
            .parse::<IpAddr>()
            .is_ok_and(|ip| ip.to_canonical().is_loopback())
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
    fn plain_links_beyond_loopback_need_insecure() {
        for (endpoint, refused) in [
            ("tcp/127.0.0.1:7447", false),
            ("tcp/127.3.2.1:7447", false),
            ("tcp/localhost:7447", false),
            ("tcp/[::1]:7447", false),
            ("udp/127.0.0.1:7447", false),
            ("tls/router:7447", false),
            ("tls/0.0.0.0:7447", false),
            ("tls/10.0.0.5:7447", false),
            ("unixsock-stream//tmp/corral.sock", false),
            ("tcp/0.0.0.0:7447", true),
            ("tcp/[::]:7447", true),
            ("tcp/10.0.0.5:7447", true),
            ("tcp/router:7447", true),
            ("tcp/localhost.example.org:7447", true),
            ("udp/192.168.1.2:7447", true),
            ("tcp/10.0.0.5:7447#iface=eth0", true),
            ("tcp/127.0.0.1:7447?prio=1-7", false),
        ] {
            assert_eq!(
                is_in_the_clear_beyond_loopback(endpoint),
                refused,
                "{endpoint}"
            );
            for (listen, mode) in [(false, Mode::Client), (true, Mode::Router)] {
                let mut cfg = if listen {
                    BusConfig::router(vec![endpoint.into()])
                } else {
                    BusConfig::client(vec![endpoint.into()])
                };
                cfg.mode = mode;
                if endpoint.starts_with("tls/") || endpoint.starts_with("unixsock") {
                    continue; // TLS needs certificates; covered by the classification above.
                }
                match cfg.to_zenoh() {
                    Err(BusError::Config { what, detail }) => {
                        assert!(refused, "{endpoint}: {what}: {detail}");
                        assert!(detail.contains(endpoint), "{detail}");
                        assert!(detail.contains("--insecure"), "{detail}");
                    }
                    Err(other) => panic!("{endpoint}: {other}"),
                    Ok(_) => assert!(!refused, "{endpoint} accepted"),
                }
                cfg.insecure = true;
                let (_, exposed) = cfg.to_zenoh_and_exposed().unwrap();
                assert_eq!(exposed.is_empty(), !refused, "{endpoint}");
            }
        }
    }

    #[test]
    fn insecure_is_off_unless_the_file_says_so() {
        let cfg: BusConfig = serde_json::from_str(r#"{"connect": ["tcp/10.0.0.5:7447"]}"#).unwrap();
        assert!(!cfg.insecure);
        assert!(cfg.to_zenoh().is_err());
        let cfg: BusConfig =
            serde_json::from_str(r#"{"connect": ["tcp/10.0.0.5:7447"], "insecure": true}"#)
                .unwrap();
        assert!(cfg.to_zenoh().is_ok());
    }

    #[test]
    fn endpoints_from_a_zenoh_file_are_checked_too() {
        let path = std::env::temp_dir().join(format!("corral-bus-{}.json5", std::process::id()));
        std::fs::write(&path, r#"{ listen: { endpoints: ["tcp/0.0.0.0:7448"] } }"#).unwrap();
        // A client keeps the file's listen endpoints (it sets none of its own).
        let mut cfg = BusConfig::client(vec!["tcp/127.0.0.1:7447".into()]);
        cfg.zenoh_config = Some(path.clone());
        let refused = cfg.to_zenoh();
        std::fs::remove_file(&path).unwrap();
        match refused {
            Err(BusError::Config { detail, .. }) => {
                assert!(detail.contains("tcp/0.0.0.0:7448"), "{detail}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bad_endpoint_is_a_config_error() {
        let cfg = BusConfig::client(vec!["not an endpoint".into()]);
        assert!(matches!(cfg.to_zenoh(), Err(BusError::Config { .. })));
    }
}
