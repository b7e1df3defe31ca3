//! Mutual TLS and the router's access-control policy.
//!
//! Every host proves who it is with a certificate signed by the deployment's authority
//! (`deploy/tls/gen-certs.sh` makes them); the certificate's common name is the identity:
//! `coordinator`, `archiver`, `gateway`, `admin`, `router`, `worker-<id>` for the worker whose
//! id is `<id>` (each worker host has its own certificate, so one stolen key is one worker), or
//! an operator id. The router requires a certificate on every link (mTLS), so a client without
//! one is refused during the handshake, and it filters every message by the identity of the
//! link it crosses ([`access_control`]).
//!
//! # The policy: allow-lists on default deny
//!
//! Nothing is allowed unless an allow rule of the link's identity names it, and there are no
//! deny rules. Zenoh 1.10 allows a message when one of the identity's allow rules for that
//! message type and direction has a key expression that *includes* the message's key
//! expression (`nodes_including` in zenoh's `net/routing/interceptor/authorization.rs`). So a
//! rule on an exact key admits that key only, and a wildcard declaration (a queryable on
//! `corral/v1/*/commit`, a subscriber on `corral/v1/**`) passes only where a rule is at least
//! as wide. No rule is wider than its identity needs: none holds `**`, and `*` stands only
//! where an identity really deals with every member of a family.
//!
//! Each grant below is a *use* of a key, which admits these messages (ingress: from the
//! identity into the router; egress: from the router to the identity):
//!
//! | use of key K | ingress | egress |
//! |---|---|---|
//! | serve | `declare_queryable` K, `reply` K | `query` K |
//! | ask | `query` K | `reply` K, `declare_queryable` K |
//! | publish | `put` K | `declare_subscriber` K |
//! | subscribe | `declare_subscriber` K | `put` K |
//! | hold | `liveliness_token` K | |
//! | watch | `declare_liveliness_subscriber` K | `liveliness_token` K |
//!
//! A publisher is told of the subscribers on its keys, and a querier of the queryables on its
//! keys: once the router has answered a client's interest in them, the client sends a put (or
//! a querier's query) only where the router declared a match (`net/routing/hat/client/` in
//! zenoh), so without these declarations nothing the publisher sends would leave it.
//!
//! The grants, keys relative to `corral/v1/`:
//!
//! | identity | serve | ask | publish | subscribe | hold | watch |
//! |---|---|---|---|---|---|---|
//! | `coordinator` | `coordinator/join/*`, `coordinator/worker/*`, `coordinator/episode`, `coordinator/status`, `coordinator/status/*`, `coordinator/archiver` | `worker/*/control`, `coordinator/status` ¹ | `session/*/*/event` ² | `session/*/*/event` | `alive/coordinator` | `alive/worker/*`, `alive/operator/*`, `alive/archiver` |
//! | `archiver` | `archiver/commit` | `coordinator/episode`, `coordinator/archiver` | | | `alive/archiver` | `alive/coordinator`, `alive/archiver` ¹ |
//! | `worker-<id>` | `worker/<id>/control`, `session/*/*/control` | `coordinator/worker/<id>`, `coordinator/episode`, `archiver/commit` | `session/*/*/obs`, `session/*/*/event` | `session/*/*/action` | `alive/worker/<id>` | `alive/coordinator`, `alive/archiver`, `alive/operator/*`, `alive/worker/<id>` ¹ |
//! | `gateway` | | `coordinator/join/*`, `session/*/*/control` | `session/*/*/action` | `session/*/*/obs`, `session/*/*/event` | `alive/operator/*` | |
//! | operator `X` | | `coordinator/join/X`, `coordinator/status/X`, `session/X/*/control` | `session/X/*/action` | `session/X/*/obs`, `session/X/*/event` | `alive/operator/X` | |
//! | `admin` | | `coordinator/status` | | | | |
//! | `router` | ³ | ³ | ³ | ³ | ³ | ³ |
//! | anyone else | | | | | | |
//!
//! ¹ For the role's own health check (`corral health …`), which runs beside it with its
//! certificate. ² The coordinator announces `Reassigned` on a lost session's events.
//! ³ A second router carries its own clients' traffic, so on a router link every message type
//! is allowed, in both directions, on exactly the keys on which some identity above may send
//! that message type (the union of their ingress keys), and on nothing wider: a router cannot
//! declare a wildcard over the coordinator's or the archiver's keys either. It can still stand
//! in for any role on those keys, as any router in the path can: guard its key like the
//! authority's.
//!
//! So only the coordinator serves the coordinator's keys and holds its presence, only the
//! archiver serves `archiver/commit` (the one way into the dataset), and each worker serves
//! only its own control key. A worker hosts sessions of any operator, so it keeps `*` for the
//! operator and session chunks, but only on the four session leaves. The gateway acts for the
//! operators who log in through it (the coordinator checks their tokens): it has an operator's
//! uses of every session but serves nothing, asks no door but `join/*`, and receives no worker's
//! control queries. An operator joins and asks for status only on its own keys
//! (`join/X`, `status/X`: a token is good only with its operator's certificate, and the status
//! shows only its own row), publishes only its own actions, asks only its own sessions'
//! control, and may not publish events (the worker's word on a session). No identity may
//! `delete` or make a liveliness query (`liveliness().get()`): corral uses neither. An identity
//! the policy does not name, such as the old shared `worker` certificate, can do nothing.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::BusError;
use crate::keys::ROOT;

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

/// Identities of the infrastructure roles (certificate common names). Workers are
/// `worker-<id>` ([`worker_identity`]); the old shared `worker` identity is refused as an
/// operator id and admitted by nothing.
pub const INFRASTRUCTURE: [&str; 5] = ["coordinator", "archiver", "gateway", "admin", "router"];

/// What a worker's identity starts with: worker `w1` presents the certificate `worker-w1`.
pub const WORKER_PREFIX: &str = "worker-";

/// The identity (certificate common name) of the worker `worker_id`.
pub fn worker_identity(worker_id: &str) -> String {
    format!("{WORKER_PREFIX}{worker_id}")
}

/// Who the router's access control admits besides the infrastructure roles: the operators (each
/// presenting a certificate named by its id) and the workers (each presenting `worker-<id>`).
///
/// In a config file: `access_control = { operators = ["alice"], workers = ["w1", "w2"] }`; a
/// plain list, the older form, is read as operator ids (and then admits no worker).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(from = "IdentitiesInFile")]
pub struct Identities {
    /// Operator ids.
    pub operators: Vec<String>,
    /// Worker ids (not identities: `w1`, which presents `worker-w1`).
    pub workers: Vec<String>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum IdentitiesInFile {
    Operators(Vec<String>),
    Both(IdentitiesTable),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IdentitiesTable {
    #[serde(default)]
    operators: Vec<String>,
    #[serde(default)]
    workers: Vec<String>,
}

impl From<IdentitiesInFile> for Identities {
    fn from(file: IdentitiesInFile) -> Identities {
        match file {
            IdentitiesInFile::Operators(operators) => Identities {
                operators,
                workers: Vec::new(),
            },
            IdentitiesInFile::Both(t) => Identities {
                operators: t.operators,
                workers: t.workers,
            },
        }
    }
}

/// Zenoh's message types, in the order rules list them.
const MESSAGES: [&str; 9] = [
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

const FLOWS: [&str; 2] = ["ingress", "egress"];

/// One use of a key; see the module documentation for the messages each admits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Use {
    Serve,
    Ask,
    Publish,
    Subscribe,
    Hold,
    Watch,
}

impl Use {
    /// The messages this use admits in `flow` (an index into [`FLOWS`]).
    fn messages(self, flow: usize) -> &'static [&'static str] {
        let (ingress, egress): (&'static [&'static str], &'static [&'static str]) = match self {
            Use::Serve => (&["declare_queryable", "reply"], &["query"]),
            Use::Ask => (&["query"], &["reply", "declare_queryable"]),
            // A client sends only where the router declared a match (module documentation).
            Use::Publish => (&["put"], &["declare_subscriber"]),
            Use::Subscribe => (&["declare_subscriber"], &["put"]),
            Use::Hold => (&["liveliness_token"], &[]),
            Use::Watch => (&["declare_liveliness_subscriber"], &["liveliness_token"]),
        };
        if flow == 0 { ingress } else { egress }
    }
}

/// The identities with grants of their own (the router's are derived from them).
enum Role<'a> {
    Coordinator,
    Archiver,
    Worker(&'a str),
    Gateway,
    Operator(&'a str),
    Admin,
}

impl Role<'_> {
    fn identity(&self) -> String {
        match self {
            Role::Coordinator => "coordinator".into(),
            Role::Archiver => "archiver".into(),
            Role::Worker(id) => worker_identity(id),
            Role::Gateway => "gateway".into(),
            Role::Operator(id) => (*id).to_string(),
            Role::Admin => "admin".into(),
        }
    }

    /// The grants of the module documentation's table, keys relative to [`ROOT`].
    fn grants(&self) -> Vec<(Use, String)> {
        use Use::*;
        let session = |op: &str, leaf: &str| format!("session/{op}/*/{leaf}");
        let mut grants: Vec<(Use, String)> = Vec::new();
        let mut add = |u: Use, keys: &[&str]| {
            grants.extend(keys.iter().map(|k| (u, (*k).to_string())));
        };
        match self {
            Role::Coordinator => {
                add(
                    Serve,
                    &[
                        "coordinator/join/*",
                        "coordinator/worker/*",
                        "coordinator/episode",
                        "coordinator/status",
                        "coordinator/status/*",
                        "coordinator/archiver",
                    ],
                );
                add(Ask, &["worker/*/control", "coordinator/status"]);
                add(Publish, &["session/*/*/event"]);
                add(Subscribe, &["session/*/*/event"]);
                add(Hold, &["alive/coordinator"]);
                add(
                    Watch,
                    &["alive/worker/*", "alive/operator/*", "alive/archiver"],
                );
            }
            Role::Archiver => {
                add(Serve, &["archiver/commit"]);
                add(Ask, &["coordinator/episode", "coordinator/archiver"]);
                add(Hold, &["alive/archiver"]);
                add(Watch, &["alive/coordinator", "alive/archiver"]);
            }
            Role::Worker(id) => {
                let control = format!("worker/{id}/control");
                let alive = format!("alive/worker/{id}");
                let hello = format!("coordinator/worker/{id}");
                add(Serve, &[&control, "session/*/*/control"]);
                add(Ask, &[&hello, "coordinator/episode", "archiver/commit"]);
                add(Publish, &["session/*/*/obs", "session/*/*/event"]);
                add(Subscribe, &["session/*/*/action"]);
                add(Hold, &[&alive]);
                add(
                    Watch,
                    &[
                        "alive/coordinator",
                        "alive/archiver",
                        "alive/operator/*",
                        &alive,
                    ],
                );
            }
            Role::Gateway => {
                add(Ask, &["coordinator/join/*", "session/*/*/control"]);
                add(Publish, &["session/*/*/action"]);
                add(Subscribe, &["session/*/*/obs", "session/*/*/event"]);
                add(Hold, &["alive/operator/*"]);
            }
            Role::Operator(op) => {
                let control = session(op, "control");
                let action = session(op, "action");
                let obs = session(op, "obs");
                let event = session(op, "event");
                let alive = format!("alive/operator/{op}");
                // Its own join key only: a token is good only with its operator's certificate.
                let join = format!("coordinator/join/{op}");
                let status = format!("coordinator/status/{op}");
                add(Ask, &[&join, &status, &control]);
                add(Publish, &[&action]);
                add(Subscribe, &[&obs, &event]);
                add(Hold, &[&alive]);
            }
            Role::Admin => add(Ask, &["coordinator/status"]),
        }
        grants
    }
}

/// Keys per flow (an index into [`FLOWS`]) and message type, in first-granted order without
/// repeats.
#[derive(Default)]
struct Allowed {
    keys: BTreeMap<(usize, &'static str), Vec<String>>,
}

impl Allowed {
    fn insert(&mut self, flow: usize, message: &'static str, key: &str) {
        let keys = self.keys.entry((flow, message)).or_default();
        if !keys.iter().any(|k| k == key) {
            keys.push(key.to_string());
        }
    }

    fn of(grants: &[(Use, String)]) -> Allowed {
        let mut allowed = Allowed::default();
        for (u, key) in grants {
            let key = format!("{ROOT}/{key}");
            for flow in 0..FLOWS.len() {
                for message in u.messages(flow) {
                    allowed.insert(flow, message, &key);
                }
            }
        }
        allowed
    }

    /// One allow rule per flow and message type that has keys, named
    /// `<identity>/<flow>/<message>` (unique: identities hold no `/`).
    fn rules(&self, identity: &str) -> Vec<Value> {
        let mut rules = Vec::new();
        for (f, flow) in FLOWS.iter().enumerate() {
            for message in MESSAGES {
                if let Some(keys) = self.keys.get(&(f, message)) {
                    rules.push(json!({
                        "id": format!("{identity}/{flow}/{message}"),
                        "permission": "allow",
                        "flows": [flow],
                        "messages": [message],
                        "key_exprs": keys,
                    }));
                }
            }
        }
        rules
    }
}

/// Checks an operator or worker id, naming `what` it is in the error.
fn check_id(what: &str, id: &str) -> Result<(), BusError> {
    let refuse = |why: &str| {
        Err(BusError::Config {
            what: "access control".into(),
            detail: format!("{what} id `{id}` cannot be used: {why}"),
        })
    };
    if !crate::keys::is_valid_id(id) {
        return refuse("it must be 1-128 letters, digits, '-', '_' or '.'");
    }
    if what == "operator" {
        if INFRASTRUCTURE.contains(&id) || id == "worker" || id.starts_with(WORKER_PREFIX) {
            return refuse(&format!(
                "it would share a certificate name with a role ({INFRASTRUCTURE:?}, `worker`, \
                 `{WORKER_PREFIX}…`)"
            ));
        }
    } else if !crate::keys::is_valid_id(&worker_identity(id)) {
        return refuse(&format!(
            "its identity `{}` is too long",
            worker_identity(id)
        ));
    }
    Ok(())
}

/// The router's `access_control` section for these operators and workers: default deny, and
/// an allow-list per identity (see the module documentation). Ids must be valid key chunks;
/// operator ids may not be a role's identity ([`INFRASTRUCTURE`], `worker`, `worker-…`).
/// Repeated ids count once.
pub fn access_control(identities: &Identities) -> Result<Value, BusError> {
    let mut roles = vec![
        Role::Coordinator,
        Role::Archiver,
        Role::Gateway,
        Role::Admin,
    ];
    let mut seen = BTreeSet::new();
    for id in &identities.workers {
        check_id("worker", id)?;
        if seen.insert(worker_identity(id)) {
            roles.push(Role::Worker(id));
        }
    }
    for id in &identities.operators {
        check_id("operator", id)?;
        if seen.insert(id.clone()) {
            roles.push(Role::Operator(id));
        }
    }
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut add = |identity: &str, allowed: &Allowed| {
        let own = allowed.rules(identity);
        let ids: Vec<&Value> = own.iter().map(|r| &r["id"]).collect();
        policies.push(json!({ "id": identity, "rules": ids, "subjects": [identity] }));
        subjects.push(json!({ "id": identity, "cert_common_names": [identity] }));
        rules.extend(own);
    };
    // What a router link may carry: every message type, both ways, on the keys on which some
    // identity may send it.
    let mut forwarded = Allowed::default();
    for role in &roles {
        let allowed = Allowed::of(&role.grants());
        add(&role.identity(), &allowed);
        for ((flow, message), keys) in &allowed.keys {
            if *flow == 0 {
                for key in keys {
                    for f in 0..FLOWS.len() {
                        forwarded.insert(f, message, key);
                    }
                }
            }
        }
    }
    add("router", &forwarded);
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
    use zenoh::key_expr::KeyExpr;

    const IN: &str = "ingress";
    const OUT: &str = "egress";
    const SERVE: &str = "declare_queryable";
    const SUB: &str = "declare_subscriber";
    const TOKEN: &str = "liveliness_token";
    const WATCH: &str = "declare_liveliness_subscriber";
    const LQUERY: &str = "liveliness_query";
    const QUERY: &str = "query";
    const REPLY: &str = "reply";
    const PUT: &str = "put";
    const DELETE: &str = "delete";

    fn policy() -> Value {
        access_control(&Identities {
            operators: vec!["alice".into(), "bob".into(), "alice".into()],
            workers: vec!["w1".into(), "w2".into()],
        })
        .unwrap()
    }

    fn strings(v: &Value) -> Vec<&str> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .collect()
    }

    /// Zenoh's decision for a link presenting `identity`, as `authorization.rs` makes it:
    /// default deny; allowed when an allow rule of a policy naming a subject with this
    /// certificate name covers the flow and the message, and one of its key expressions
    /// includes the requested one. (The policy has no deny rules: checked here too.)
    fn allows(acl: &Value, identity: &str, flow: &str, message: &str, key: &str) -> bool {
        assert_eq!(acl["default_permission"], "deny");
        let key = if key.starts_with("**") || key.starts_with("corral") {
            key.to_string()
        } else {
            format!("{ROOT}/{key}")
        };
        let requested = KeyExpr::try_from(key.as_str()).unwrap();
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| strings(&s["cert_common_names"]).contains(&identity))
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        let rule_ids: Vec<&str> = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| strings(&p["subjects"]).iter().any(|s| subjects.contains(s)))
            .flat_map(|p| strings(&p["rules"]))
            .collect();
        acl["rules"].as_array().unwrap().iter().any(|r| {
            assert_eq!(r["permission"], "allow", "{r}");
            rule_ids.contains(&r["id"].as_str().unwrap())
                && strings(&r["flows"]).contains(&flow)
                && strings(&r["messages"]).contains(&message)
                && strings(&r["key_exprs"])
                    .iter()
                    .any(|k| KeyExpr::try_from(*k).unwrap().includes(&requested))
        })
    }

    /// `(identity, flow, message, key, allowed)`; keys relative to `corral/v1/`.
    fn check(acl: &Value, cases: &[(&str, &str, &str, &str, bool)]) {
        let wrong: Vec<String> = cases
            .iter()
            .filter(|(id, flow, msg, key, want)| allows(acl, id, flow, msg, key) != *want)
            .map(|(id, flow, msg, key, want)| {
                let verdict = if *want { "denied" } else { "allowed" };
                format!("{id} {flow} {msg} {key}: {verdict}")
            })
            .collect();
        assert!(wrong.is_empty(), "{wrong:#?}");
    }

    #[test]
    fn the_coordinator_serves_its_doors_and_nothing_else() {
        let acl = policy();
        let c = "coordinator";
        let mut cases = Vec::new();
        for key in [
            "coordinator/join/*",
            "coordinator/worker/*",
            "coordinator/episode",
            "coordinator/status",
            "coordinator/status/*",
            "coordinator/archiver",
        ] {
            cases.extend([
                (c, IN, SERVE, key, true),
                (c, IN, REPLY, key, true),
                (c, OUT, QUERY, key, true),
            ]);
        }
        cases.extend([
            (c, IN, QUERY, "worker/w1/control", true),
            (c, IN, QUERY, "worker/w9/control", true),
            (c, OUT, REPLY, "worker/w1/control", true),
            (c, IN, QUERY, "coordinator/status", true),
            (c, OUT, REPLY, "coordinator/status", true),
            (c, IN, TOKEN, "alive/coordinator", true),
            (c, IN, WATCH, "alive/worker/*", true),
            (c, IN, WATCH, "alive/operator/*", true),
            (c, IN, WATCH, "alive/archiver", true),
            (c, OUT, TOKEN, "alive/worker/w1", true),
            (c, OUT, TOKEN, "alive/operator/alice", true),
            (c, OUT, TOKEN, "alive/archiver", true),
            (c, IN, SUB, "session/*/*/event", true),
            (c, OUT, PUT, "session/alice/s1/event", true),
            (c, IN, PUT, "session/alice/s1/event", true),
            // Not the coordinator's.
            (c, IN, SERVE, "archiver/commit", false),
            (c, IN, SERVE, "worker/w1/control", false),
            (c, IN, SERVE, "session/alice/s1/control", false),
            (c, IN, SERVE, "coordinator/impostor", false),
            (c, OUT, QUERY, "archiver/commit", false),
            (c, IN, QUERY, "archiver/commit", false),
            (c, IN, TOKEN, "alive/archiver", false),
            (c, IN, TOKEN, "alive/worker/w1", false),
            (c, IN, PUT, "session/alice/s1/action", false),
            (c, IN, PUT, "session/alice/s1/obs", false),
            (c, IN, SUB, "session/*/*/action", false),
            (c, IN, SUB, "session/alice/s1/obs", false),
            (c, IN, DELETE, "session/alice/s1/event", false),
            (c, IN, LQUERY, "alive/worker/*", false),
        ]);
        check(&acl, &cases);
    }

    #[test]
    fn the_archiver_serves_only_the_commit_key() {
        let a = "archiver";
        check(
            &policy(),
            &[
                (a, IN, SERVE, "archiver/commit", true),
                (a, IN, REPLY, "archiver/commit", true),
                (a, OUT, QUERY, "archiver/commit", true),
                (a, IN, TOKEN, "alive/archiver", true),
                (a, IN, QUERY, "coordinator/episode", true),
                (a, IN, QUERY, "coordinator/archiver", true),
                (a, OUT, REPLY, "coordinator/archiver", true),
                (a, IN, WATCH, "alive/coordinator", true),
                (a, OUT, TOKEN, "alive/coordinator", true),
                (a, IN, WATCH, "alive/archiver", true),
                (a, IN, SERVE, "coordinator/episode", false),
                (a, IN, SERVE, "coordinator/join", false),
                (a, IN, QUERY, "coordinator/join", false),
                (a, IN, QUERY, "coordinator/status", false),
                (a, IN, QUERY, "worker/w1/control", false),
                (a, OUT, QUERY, "coordinator/join", false),
                (a, IN, TOKEN, "alive/coordinator", false),
                (a, IN, SUB, "session/*/*/event", false),
                (a, IN, PUT, "session/alice/s1/event", false),
            ],
        );
    }

    #[test]
    fn each_worker_serves_only_its_own_control_and_the_session_leaves() {
        let w = "worker-w1";
        check(
            &policy(),
            &[
                (w, IN, SERVE, "worker/w1/control", true),
                (w, IN, REPLY, "worker/w1/control", true),
                (w, OUT, QUERY, "worker/w1/control", true),
                (w, IN, SERVE, "session/alice/s1/control", true),
                (w, OUT, QUERY, "session/bob/s2/control", true),
                (w, IN, REPLY, "session/bob/s2/control", true),
                (w, IN, TOKEN, "alive/worker/w1", true),
                (w, IN, QUERY, "coordinator/worker/w1", true),
                (w, IN, QUERY, "coordinator/worker/w2", false),
                (w, IN, QUERY, "coordinator/worker/*", false),
                (w, IN, QUERY, "coordinator/episode", true),
                (w, IN, QUERY, "archiver/commit", true),
                (w, OUT, REPLY, "archiver/commit", true),
                (w, IN, WATCH, "alive/coordinator", true),
                (w, IN, WATCH, "alive/archiver", true),
                (w, IN, WATCH, "alive/operator/*", true),
                (w, OUT, TOKEN, "alive/operator/bob", true),
                (w, IN, SUB, "session/alice/s1/action", true),
                (w, OUT, PUT, "session/alice/s1/action", true),
                (w, IN, PUT, "session/alice/s1/obs", true),
                (w, IN, PUT, "session/bob/s1/event", true),
                (w, OUT, SUB, "session/alice/s1/event", true),
                (w, OUT, SUB, "session/*/*/event", true),
                (w, OUT, SERVE, "archiver/commit", true),
                (w, OUT, SUB, "session/alice/s1/action", false),
                // Another worker's, the coordinator's and the archiver's.
                (w, IN, SERVE, "worker/w2/control", false),
                (w, OUT, QUERY, "worker/w2/control", false),
                (w, IN, REPLY, "worker/w2/control", false),
                (w, IN, SERVE, "archiver/commit", false),
                (w, IN, SERVE, "coordinator/worker/w1", false),
                (w, IN, SERVE, "coordinator/join", false),
                (w, IN, TOKEN, "alive/worker/w2", false),
                (w, IN, TOKEN, "alive/archiver", false),
                (w, IN, TOKEN, "alive/coordinator", false),
                (w, IN, TOKEN, "alive/operator/alice", false),
                (w, IN, QUERY, "coordinator/join", false),
                (w, IN, QUERY, "coordinator/status", false),
                (w, IN, QUERY, "coordinator/archiver", false),
                (w, IN, QUERY, "worker/w2/control", false),
                (w, IN, PUT, "session/alice/s1/action", false),
                (w, IN, PUT, "coordinator/episode", false),
                (w, IN, SUB, "session/alice/s1/obs", false),
                (w, IN, SUB, "session/*/*/event", false),
                ("worker-w2", IN, SERVE, "worker/w2/control", true),
                ("worker-w2", IN, SERVE, "worker/w1/control", false),
                ("worker-w2", IN, TOKEN, "alive/worker/w1", false),
                // The old shared identity and a worker the router was not told of.
                ("worker", IN, SERVE, "worker/w1/control", false),
                ("worker", IN, QUERY, "archiver/commit", false),
                ("worker-w9", IN, SERVE, "worker/w9/control", false),
                ("worker-w9", IN, QUERY, "archiver/commit", false),
            ],
        );
    }

    #[test]
    fn the_gateway_acts_as_an_operator_of_every_session_and_serves_nothing() {
        let g = "gateway";
        check(
            &policy(),
            &[
                (g, IN, QUERY, "coordinator/join/alice", true),
                (g, IN, QUERY, "coordinator/join/bob", true),
                (g, OUT, REPLY, "coordinator/join/alice", true),
                (g, IN, QUERY, "session/alice/s1/control", true),
                (g, OUT, REPLY, "session/alice/s1/control", true),
                (g, IN, SUB, "session/alice/s1/obs", true),
                (g, IN, SUB, "session/bob/s1/event", true),
                (g, OUT, PUT, "session/alice/s1/obs", true),
                (g, IN, PUT, "session/alice/s1/action", true),
                (g, IN, TOKEN, "alive/operator/alice", true),
                (g, IN, SERVE, "coordinator/join/*", false),
                (g, IN, QUERY, "coordinator/status/alice", false),
                (g, IN, SERVE, "session/alice/s1/control", false),
                (g, IN, SERVE, "archiver/commit", false),
                (g, IN, SERVE, "worker/w1/control", false),
                (g, OUT, QUERY, "coordinator/join/alice", false),
                (g, OUT, QUERY, "session/alice/s1/control", false),
                (g, IN, QUERY, "coordinator/worker/w1", false),
                (g, IN, QUERY, "coordinator/episode", false),
                (g, IN, QUERY, "coordinator/archiver", false),
                (g, IN, QUERY, "coordinator/status", false),
                (g, IN, QUERY, "archiver/commit", false),
                (g, IN, QUERY, "worker/w1/control", false),
                (g, IN, PUT, "session/alice/s1/event", false),
                (g, IN, PUT, "session/alice/s1/obs", false),
                (g, IN, SUB, "session/alice/s1/action", false),
                (g, IN, TOKEN, "alive/worker/w1", false),
                (g, IN, TOKEN, "alive/coordinator", false),
            ],
        );
    }

    #[test]
    fn an_operator_is_confined_to_its_own_sessions_and_cannot_publish_events() {
        let o = "alice";
        check(
            &policy(),
            &[
                (o, IN, QUERY, "coordinator/join/alice", true),
                (o, IN, QUERY, "coordinator/status/alice", true),
                (o, OUT, REPLY, "coordinator/join/alice", true),
                // Another operator's join (alice's certificate with bob's token) and status,
                // and every operator's status, are not hers to ask.
                (o, IN, QUERY, "coordinator/join/bob", false),
                (o, IN, QUERY, "coordinator/join/*", false),
                (o, IN, QUERY, "coordinator/status/bob", false),
                (o, IN, QUERY, "coordinator/status", false),
                (o, IN, QUERY, "session/alice/s1/control", true),
                (o, OUT, REPLY, "session/alice/s1/control", true),
                (o, IN, TOKEN, "alive/operator/alice", true),
                (o, IN, PUT, "session/alice/s1/action", true),
                (o, IN, SUB, "session/alice/s1/obs", true),
                (o, IN, SUB, "session/alice/*/event", true),
                (o, OUT, PUT, "session/alice/s1/obs", true),
                (o, OUT, PUT, "session/alice/s1/event", true),
                (o, OUT, SUB, "session/alice/s1/action", true),
                (o, OUT, SERVE, "session/alice/s1/control", true),
                (o, OUT, SUB, "session/bob/s1/action", false),
                (o, OUT, SUB, "session/*/*/action", false),
                (o, OUT, SERVE, "session/bob/s1/control", false),
                (o, IN, PUT, "session/alice/s1/event", false),
                (o, IN, PUT, "session/alice/s1/obs", false),
                (o, IN, PUT, "session/bob/s1/action", false),
                (o, IN, QUERY, "session/bob/s1/control", false),
                (o, OUT, REPLY, "session/bob/s1/control", false),
                (o, IN, QUERY, "coordinator/worker/w1", false),
                (o, IN, QUERY, "coordinator/episode", false),
                (o, IN, QUERY, "coordinator/archiver", false),
                (o, IN, QUERY, "archiver/commit", false),
                (o, IN, QUERY, "worker/w1/control", false),
                (o, IN, SUB, "session/bob/s1/obs", false),
                (o, IN, SUB, "session/*/s1/obs", false),
                (o, IN, SUB, "session/alice/s1/action", false),
                (o, OUT, PUT, "session/bob/s1/obs", false),
                (o, OUT, PUT, "session/alice/s1/action", false),
                (o, IN, TOKEN, "alive/operator/bob", false),
                (o, IN, SERVE, "session/alice/s1/control", false),
                (o, IN, SERVE, "coordinator/join/alice", false),
                ("bob", IN, PUT, "session/bob/s1/action", true),
                ("bob", IN, PUT, "session/alice/s1/action", false),
                ("bob", IN, QUERY, "coordinator/join/bob", true),
                ("bob", IN, QUERY, "coordinator/join/alice", false),
                ("carol", IN, QUERY, "coordinator/join/carol", false),
            ],
        );
    }

    #[test]
    fn admin_may_only_ask_for_status_and_strangers_nothing() {
        let acl = policy();
        check(
            &acl,
            &[
                ("admin", IN, QUERY, "coordinator/status", true),
                ("admin", OUT, REPLY, "coordinator/status", true),
                ("admin", IN, QUERY, "coordinator/join/alice", false),
                ("admin", IN, SUB, "session/*/*/event", false),
                ("admin", IN, TOKEN, "alive/operator/admin", false),
            ],
        );
        for stranger in ["mallory", "worker", "Coordinator", ""] {
            for flow in FLOWS {
                for message in MESSAGES {
                    for key in ["coordinator/status", "session/alice/s1/obs", "**"] {
                        assert!(
                            !allows(&acl, stranger, flow, message, key),
                            "{stranger:?} {flow} {message} {key}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_router_carries_what_some_identity_may_send_and_nothing_wider() {
        let r = "router";
        let mut cases = Vec::new();
        for flow in FLOWS {
            cases.extend([
                (r, flow, PUT, "session/alice/s1/action", true),
                (r, flow, PUT, "session/alice/s1/event", true),
                (r, flow, SUB, "session/*/*/event", true),
                (r, flow, SERVE, "archiver/commit", true),
                (r, flow, SERVE, "worker/w1/control", true),
                (r, flow, QUERY, "worker/w2/control", true),
                (r, flow, REPLY, "worker/w2/control", true),
                (r, flow, TOKEN, "alive/worker/w1", true),
                (r, flow, WATCH, "alive/worker/*", true),
                (r, flow, SERVE, "worker/w9/control", false),
                (r, flow, SERVE, "worker/*/control", false),
                (r, flow, TOKEN, "alive/worker/w9", false),
                (r, flow, TOKEN, "alive/worker/*", false),
                (r, flow, SUB, "session/**", false),
                (r, flow, DELETE, "session/alice/s1/action", false),
                (r, flow, LQUERY, "alive/coordinator", false),
            ]);
        }
        check(&policy(), &cases);
    }

    /// Every identity asks for every message type on wide key expressions, both ways: only an
    /// identity's own exact grant passes (the coordinator asks every worker's control key).
    #[test]
    fn wildcards_are_refused_unless_they_are_the_identitys_own_key() {
        let acl = policy();
        let wide = [
            "corral/v1/*/commit",
            "corral/v1/*/join",
            "corral/v1/**",
            "corral/v1/coordinator/*",
            "corral/v1/coordinator/**",
            "corral/v1/archiver/*",
            "corral/v1/session/**",
            "corral/v1/session/*/**",
            "corral/v1/worker/*/control",
            "corral/v1/worker/**",
            "corral/v1/alive/**",
            "corral/v1/alive/*",
            "corral/**",
            "**",
        ];
        let identities = [
            "coordinator",
            "archiver",
            "worker-w1",
            "gateway",
            "alice",
            "admin",
            "router",
            "mallory",
            "worker",
        ];
        let mut allowed = Vec::new();
        for id in identities {
            for flow in FLOWS {
                for message in MESSAGES {
                    for key in wide {
                        if allows(&acl, id, flow, message, key) {
                            allowed.push(format!("{id} {flow} {message} {key}"));
                        }
                    }
                }
            }
        }
        assert_eq!(
            allowed,
            [
                "coordinator ingress query corral/v1/worker/*/control",
                "coordinator egress reply corral/v1/worker/*/control",
                // Being told of such a queryable: none can be declared (see the router's).
                "coordinator egress declare_queryable corral/v1/worker/*/control",
                "router ingress query corral/v1/worker/*/control",
                "router egress query corral/v1/worker/*/control",
            ]
        );
    }

    #[test]
    fn no_rule_is_wider_than_a_family_under_the_root() {
        let acl = policy();
        for rule in acl["rules"].as_array().unwrap() {
            assert_eq!(rule["permission"], "allow");
            for key in strings(&rule["key_exprs"]) {
                assert!(key.starts_with("corral/v1/"), "{rule}");
                assert!(!key.contains("**"), "{rule}");
            }
        }
        // Each identity once, alice counted once.
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        assert_eq!(
            subjects,
            [
                "coordinator",
                "archiver",
                "gateway",
                "admin",
                "worker-w1",
                "worker-w2",
                "alice",
                "bob",
                "router"
            ]
        );
    }

    #[test]
    fn an_id_cannot_take_a_role_name_or_a_wildcard() {
        let operators = |id: &str| Identities {
            operators: vec![id.into()],
            workers: vec!["w1".into()],
        };
        for bad in [
            "worker",
            "worker-w1",
            "worker-x",
            "coordinator",
            "admin",
            "router",
            "gateway",
            "archiver",
            "a/b",
            "**",
            "",
        ] {
            assert!(access_control(&operators(bad)).is_err(), "{bad:?}");
        }
        assert!(access_control(&operators("workers")).is_ok());
        let long = "w".repeat(128);
        for bad in ["a/b", "*", "", long.as_str()] {
            let ids = Identities {
                operators: vec![],
                workers: vec![bad.into()],
            };
            assert!(access_control(&ids).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn identities_read_from_a_table_or_the_older_list() {
        let table: Identities =
            serde_json::from_str(r#"{"operators": ["alice"], "workers": ["w1"]}"#).unwrap();
        assert_eq!(
            table,
            Identities {
                operators: vec!["alice".into()],
                workers: vec!["w1".into()],
            }
        );
        let list: Identities = serde_json::from_str(r#"["alice", "bob"]"#).unwrap();
        assert_eq!(list.operators, ["alice", "bob"]);
        assert!(list.workers.is_empty());
        assert!(serde_json::from_str::<Identities>(r#"{"operaters": ["alice"]}"#).is_err());
        let again: Identities =
            serde_json::from_value(serde_json::to_value(&table).unwrap()).unwrap();
        assert_eq!(again, table);
    }

    /// Zenoh itself takes the policy: a router opens with it (an unknown subject, a repeated
    /// rule id or a bad key expression would make the open fail).
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn zenoh_accepts_the_policy() {
        let mut config = zenoh::Config::default();
        let endpoint = crate::free_tcp_endpoint().unwrap();
        for (key, value) in [
            ("mode", "\"router\"".to_string()),
            ("listen/endpoints", format!("[\"{endpoint}\"]")),
            ("scouting/multicast/enabled", "false".into()),
            ("access_control", policy().to_string()),
        ] {
            config.insert_json5(key, &value).unwrap();
        }
        let session = zenoh::open(config).await.unwrap();
        session.close().await.unwrap();
    }
}
