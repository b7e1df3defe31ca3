//! Mutual TLS and the router's access-control policy.
//!
//! Every host proves who it is with a certificate signed by the deployment's authority
//! (`deploy/tls/gen-certs.sh` makes them); the certificate's common name is the identity:
//! `coordinator`, `archiver`, `worker`, `gateway`, `router`, or an operator id. The router
//! requires a certificate on every link (mTLS), so a client without one is refused during the
//! handshake, and it filters every message by the identity of the link it crosses
//! ([`access_control`]):
//!
//! - an operator may ask the coordinator for work and status, hold its own presence token,
//!   publish actions and send control queries only under `corral/v1/session/<its id>/…`, and
//!   receive only the observations, events and replies of its own sessions;
//! - workers, the gateway and routers may use the session keys of every operator, but may not
//!   declare the coordinator's or the archiver's queryables or presence tokens: only the
//!   coordinator holds the coordinator's role, only the archiver the archiver's (and with it
//!   the only way into the dataset);
//! - anything else is denied, so an identity the policy does not know can do nothing.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::BusError;
use crate::keys::ROOT;

/// Identities of the infrastructure roles (certificate common names).
pub const INFRASTRUCTURE: [&str; 5] = ["coordinator", "archiver", "worker", "gateway", "router"];

/// Mutual TLS for one role: the directory of certificates and the identity it presents.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// Directory holding `ca.pem`, `<identity>.pem` and `<identity>-key.pem`.
    pub dir: PathBuf,
    /// This role's identity: the common name of its certificate. Empty in a config file: the
    /// role's own name (or the operator id), filled in by the command line.
    #[serde(default)]
    pub identity: String,
}

impl TlsConfig {
    /// The authority's certificate.
    pub fn ca(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }

    /// This role's certificate.
    pub fn certificate(&self) -> PathBuf {
        self.dir.join(format!("{}.pem", self.identity))
    }

    /// This role's private key.
    pub fn private_key(&self) -> PathBuf {
        self.dir.join(format!("{}-key.pem", self.identity))
    }

    /// The three files, checked to exist, as Zenoh's `transport/link/tls` settings.
    pub(crate) fn zenoh_settings(&self, listens: bool) -> Result<Vec<(String, Value)>, BusError> {
        if !crate::keys::is_valid_id(&self.identity) {
            return Err(BusError::Config {
                what: "tls identity".into(),
                detail: format!(
                    "`{}` is not a valid identity (letters, digits, '-', '_', '.')",
                    self.identity
                ),
            });
        }
        let files = [
            ("the certificate authority", self.ca()),
            ("this role's certificate", self.certificate()),
            ("this role's private key", self.private_key()),
        ];
        for (what, path) in &files {
            if !path.is_file() {
                return Err(BusError::Config {
                    what: format!("tls ({what})"),
                    detail: format!(
                        "{} does not exist (make it with deploy/tls/gen-certs.sh {} {})",
                        path.display(),
                        self.dir.display(),
                        self.identity
                    ),
                });
            }
        }
        let path = |p: &Path| Value::String(p.display().to_string());
        let base = "transport/link/tls";
        let mut settings = vec![
            (format!("{base}/root_ca_certificate"), path(&self.ca())),
            (
                format!("{base}/connect_certificate"),
                path(&self.certificate()),
            ),
            (
                format!("{base}/connect_private_key"),
                path(&self.private_key()),
            ),
            (
                format!("{base}/close_link_on_expiration"),
                Value::Bool(true),
            ),
            // Both sides: a listener demands the peer's certificate, and a client sends its own
            // only when this is on.
            (format!("{base}/enable_mtls"), Value::Bool(true)),
        ];
        if listens {
            settings.extend([
                (
                    format!("{base}/listen_certificate"),
                    path(&self.certificate()),
                ),
                (
                    format!("{base}/listen_private_key"),
                    path(&self.private_key()),
                ),
            ]);
        }
        Ok(settings)
    }
}

const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
];

/// The router's `access_control` section for these operators: default deny; see the module
/// documentation for what each identity may do. Operator ids must be valid key chunks and may
/// not be one of the [`INFRASTRUCTURE`] identities.
pub fn access_control(operators: &[String]) -> Result<Value, BusError> {
    let mut rules = vec![
        json!({
            "id": "infrastructure",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": ALL_MESSAGES,
            "key_exprs": [format!("{ROOT}/**")],
        }),
        json!({
            "id": "not-the-coordinator",
            "permission": "deny",
            "flows": ["ingress"],
            "messages": ["declare_queryable", "liveliness_token", "put", "delete"],
            "key_exprs": [
                format!("{ROOT}/coordinator/**"),
                format!("{ROOT}/alive/coordinator"),
            ],
        }),
        json!({
            "id": "not-the-archiver",
            "permission": "deny",
            "flows": ["ingress"],
            "messages": ["declare_queryable", "liveliness_token", "put", "delete"],
            "key_exprs": [
                format!("{ROOT}/archiver/**"),
                format!("{ROOT}/alive/archiver"),
            ],
        }),
    ];
    let mut subjects: Vec<Value> = INFRASTRUCTURE
        .iter()
        .map(|id| json!({ "id": id, "cert_common_names": [id] }))
        .collect();
    let mut policies = vec![
        json!({
            "id": "infrastructure",
            "rules": ["infrastructure"],
            "subjects": INFRASTRUCTURE,
        }),
        json!({
            "id": "only-the-coordinator",
            "rules": ["not-the-coordinator"],
            "subjects": ["archiver", "worker", "gateway", "router"],
        }),
        json!({
            "id": "only-the-archiver",
            "rules": ["not-the-archiver"],
            "subjects": ["coordinator", "worker", "gateway", "router"],
        }),
    ];
    let mut seen = std::collections::BTreeSet::new();
    for op in operators {
        if !crate::keys::is_valid_id(op) || INFRASTRUCTURE.contains(&op.as_str()) {
            return Err(BusError::Config {
                what: "access control".into(),
                detail: format!(
                    "operator id `{op}` cannot be used: it must be a valid key chunk and not \
                     one of {INFRASTRUCTURE:?}"
                ),
            });
        }
        if !seen.insert(op.as_str()) {
            continue;
        }
        let session = format!("{ROOT}/session/{op}/*");
        // What an operator talks about: the coordinator's two doors and its own sessions.
        let keys: Vec<String> = [
            format!("{ROOT}/coordinator/join"),
            format!("{ROOT}/coordinator/status"),
        ]
        .into_iter()
        .chain(
            ["action", "control", "obs", "event"]
                .iter()
                .map(|k| format!("{session}/{k}")),
        )
        .collect();
        let mut ingress_keys = keys.clone();
        ingress_keys.push(format!("{ROOT}/alive/operator/{op}"));
        let ingress = format!("operator-{op}-ingress");
        let egress = format!("operator-{op}-egress");
        rules.push(json!({
            "id": ingress,
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["put", "query", "declare_subscriber", "liveliness_token"],
            "key_exprs": ingress_keys,
        }));
        rules.push(json!({
            "id": egress,
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "reply", "declare_subscriber", "declare_queryable"],
            "key_exprs": keys,
        }));
        subjects.push(json!({ "id": format!("operator-{op}"), "cert_common_names": [op] }));
        policies.push(json!({
            "id": format!("operator-{op}"),
            "rules": [ingress, egress],
            "subjects": [format!("operator-{op}")],
        }));
    }
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_denies_by_default_and_names_each_operator_once() {
        let acl = access_control(&["alice".into(), "bob".into(), "alice".into()]).unwrap();
        assert_eq!(acl["default_permission"], "deny");
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        assert_eq!(
            subjects
                .iter()
                .filter(|s| s.starts_with("operator-"))
                .count(),
            2,
            "{subjects:?}"
        );
        let alice_in = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == "operator-alice-ingress")
            .unwrap();
        let keys: Vec<&str> = alice_in["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap())
            .collect();
        assert!(
            keys.contains(&"corral/v1/session/alice/*/action"),
            "{keys:?}"
        );
        assert!(keys.iter().all(|k| !k.contains("/bob/")), "{keys:?}");
    }

    #[test]
    fn an_operator_cannot_take_a_role_name_or_a_wildcard() {
        for bad in ["worker", "coordinator", "a/b", "**", ""] {
            assert!(access_control(&[bad.to_string()]).is_err(), "{bad:?}");
        }
    }
}
