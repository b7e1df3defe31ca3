//! The operator registry: who may join, proved by a token that is stored only as a salted hash.
//!
//! Format of a stored token: `blake3$<salt: 32 hex digits>$<hash: 64 hex digits>`, where the hash
//! is BLAKE3 in key-derivation mode (context [`TOKEN_CONTEXT`]) over the 16 salt bytes followed
//! by the token's UTF-8 bytes. Make one with [`hash_token`] (a fixed salt) or
//! [`hash_token_random`] (a fresh salt from the OS):
//!
//! ```
//! let stored = corral_coordinator::hash_token(&[7u8; 16], "s3cret");
//! assert!(stored.starts_with("blake3$07070707"));
//! let parsed = corral_coordinator::TokenHash::parse(&stored).unwrap();
//! assert!(parsed.verify("s3cret") && !parsed.verify("guess"));
//! ```
//!
//! Why BLAKE3 and not a slow password hash (argon2): tokens are machine-generated secrets of
//! 128 bits or more, not passwords people choose, so an offline guess is hopeless at any hash
//! speed; a fast hash keeps a join well under a millisecond (see the assignment benchmark). The
//! salt still makes equal tokens hash differently and defeats precomputed tables. If tokens ever
//! become human-chosen passwords, switch the scheme (the `blake3$` prefix leaves room for that).

use std::collections::{HashMap, HashSet};

use serde::{Deserialize, Serialize};

use crate::CoordinatorError;

/// BLAKE3 key-derivation context of operator tokens. Changing it invalidates every stored hash.
pub const TOKEN_CONTEXT: &str = "corral operator token v1";

/// Salt length, bytes.
pub const SALT_LEN: usize = 16;

/// One operator of the registry, as written in the config.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorEntry {
    /// Operator id (letters, digits, `-`, `_`, `.`).
    pub id: String,
    /// The operator's token, hashed: `blake3$<salt-hex>$<hash-hex>` (see [`hash_token`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token_hash: Option<String>,
    /// DEPRECATED — a plain-text token. Still accepted so that old config files keep working;
    /// it is hashed when the registry is built and never kept in memory. Use `token_hash`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
    /// Proficiency label copied into every episode, e.g. `worse`, `okay`, `better`.
    #[serde(default)]
    pub proficiency: String,
}

impl OperatorEntry {
    /// An entry whose token is hashed now with a fresh salt (embedded operators, tests).
    pub fn with_token(
        id: &str,
        token: &str,
        proficiency: &str,
    ) -> Result<OperatorEntry, CoordinatorError> {
        Ok(OperatorEntry {
            id: id.to_string(),
            token_hash: Some(hash_token_random(token)?),
            token: None,
            proficiency: proficiency.to_string(),
        })
    }
}

/// A parsed stored token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TokenHash {
    salt: [u8; SALT_LEN],
    hash: blake3::Hash,
}

impl TokenHash {
    /// Parses `blake3$<salt-hex>$<hash-hex>`.
    pub fn parse(stored: &str) -> Result<TokenHash, String> {
        let mut parts = stored.split('$');
        let (Some(scheme), Some(salt), Some(hash), None) =
            (parts.next(), parts.next(), parts.next(), parts.next())
        else {
            return Err("expected `blake3$<salt-hex>$<hash-hex>`".into());
        };
        if scheme != "blake3" {
            return Err(format!(
                "unknown token hash scheme `{scheme}` (only `blake3`)"
            ));
        }
        let salt: [u8; SALT_LEN] = from_hex(salt)
            .and_then(|v| v.try_into().ok())
            .ok_or_else(|| format!("the salt must be {} hex digits", SALT_LEN * 2))?;
        let hash = blake3::Hash::from_hex(hash).map_err(|_| "the hash must be 64 hex digits")?;
        Ok(TokenHash { salt, hash })
    }

    /// Whether `token` is the one hashed (constant-time comparison).
    pub fn verify(&self, token: &str) -> bool {
        // `blake3::Hash`'s `==` is constant-time.
        digest(&self.salt, token) == self.hash
    }
}

fn digest(salt: &[u8; SALT_LEN], token: &str) -> blake3::Hash {
    let mut h = blake3::Hasher::new_derive_key(TOKEN_CONTEXT);
    h.update(salt);
    h.update(token.as_bytes());
    h.finalize()
}

/// The stored form of `token` with `salt`: `blake3$<salt-hex>$<hash-hex>`.
pub fn hash_token(salt: &[u8; SALT_LEN], token: &str) -> String {
    format!("blake3${}${}", to_hex(salt), digest(salt, token).to_hex())
}

/// The stored form of `token` with a fresh random salt.
pub fn hash_token_random(token: &str) -> Result<String, CoordinatorError> {
    let mut salt = [0u8; SALT_LEN];
    getrandom::fill(&mut salt).map_err(|e| CoordinatorError::Random(e.to_string()))?;
    Ok(hash_token(&salt, token))
}

fn to_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn from_hex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) || !s.is_ascii() {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

/// A registered operator.
#[derive(Debug, Clone)]
pub(crate) struct Operator {
    pub(crate) id: String,
    pub(crate) proficiency: String,
    token: TokenHash,
}

/// Who may join.
#[derive(Debug, Clone, Default)]
pub(crate) struct Registry {
    operators: Vec<Operator>,
    by_id: HashMap<String, usize>,
    /// Ids revoked in the registry file: refused with a reason that says so.
    revoked: HashSet<String>,
}

impl Registry {
    /// Builds the registry, hashing deprecated plain tokens. Errors name the operator.
    pub(crate) fn new(entries: &[OperatorEntry]) -> Result<Registry, CoordinatorError> {
        let bad = |m: String| CoordinatorError::Config(m);
        let mut reg = Registry::default();
        for e in entries {
            if !corral_bus::keys::is_valid_id(&e.id) {
                return Err(bad(format!(
                    "operator id `{}` must be letters, digits, `-`, `_`, `.`",
                    e.id
                )));
            }
            let token = match (&e.token_hash, &e.token) {
                (Some(h), None) => TokenHash::parse(h)
                    .map_err(|m| bad(format!("operator `{}`: token_hash: {m}", e.id)))?,
                (None, Some(t)) if t.is_empty() => {
                    return Err(bad(format!("operator `{}` has an empty token", e.id)));
                }
                (None, Some(t)) => {
                    tracing::warn!(operator = %e.id, "plain-text token in the registry (deprecated): store `token_hash` instead");
                    TokenHash::parse(&hash_token_random(t)?)
                        .map_err(|m| bad(format!("operator `{}`: {m}", e.id)))?
                }
                (Some(_), Some(_)) => {
                    return Err(bad(format!(
                        "operator `{}`: give `token_hash` or `token`, not both",
                        e.id
                    )));
                }
                (None, None) => {
                    return Err(bad(format!("operator `{}` has no token_hash", e.id)));
                }
            };
            if reg.by_id.contains_key(&e.id) {
                return Err(bad(format!("operator `{}` is listed twice", e.id)));
            }
            reg.by_id.insert(e.id.clone(), reg.operators.len());
            reg.operators.push(Operator {
                id: e.id.clone(),
                proficiency: e.proficiency.clone(),
                token,
            });
        }
        Ok(reg)
    }

    /// Marks ids as revoked (they are not among the operators): their joins are refused as such.
    pub(crate) fn set_revoked(&mut self, ids: impl IntoIterator<Item = String>) {
        self.revoked = ids.into_iter().collect();
    }

    /// Revoked ids (not operators; kept so the plan's operator count can include them).
    pub(crate) fn revoked_len(&self) -> usize {
        self.revoked.len()
    }

    pub(crate) fn len(&self) -> usize {
        self.operators.len()
    }

    pub(crate) fn operators(&self) -> &[Operator] {
        &self.operators
    }

    pub(crate) fn get(&self, id: &str) -> Option<&Operator> {
        self.by_id.get(id).map(|&i| &self.operators[i])
    }

    /// The operator, if `token` is theirs; otherwise why not (shown to the client).
    pub(crate) fn authenticate(&self, id: &str, token: &str) -> Result<&Operator, String> {
        let Some(op) = self.get(id) else {
            if self.revoked.contains(id) {
                return Err(format!("operator `{id}` is revoked"));
            }
            return Err(format!("unknown operator `{id}`"));
        };
        if !op.token.verify(token) {
            return Err("bad token".into());
        }
        Ok(op)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hash_verifies_only_its_token_and_salts_differ() {
        let a = hash_token(&[1; 16], "tok");
        assert_eq!(a, hash_token(&[1; 16], "tok"), "deterministic for a salt");
        assert_ne!(a, hash_token(&[2; 16], "tok"), "the salt changes the hash");
        assert_eq!(
            a.split('$').map(str::len).collect::<Vec<_>>(),
            vec![6, 32, 64]
        );
        let h = TokenHash::parse(&a).unwrap();
        assert!(h.verify("tok"));
        assert!(!h.verify("tok "));
        assert!(!h.verify(""));
        let r1 = hash_token_random("tok").unwrap();
        let r2 = hash_token_random("tok").unwrap();
        assert_ne!(r1, r2);
        assert!(TokenHash::parse(&r1).unwrap().verify("tok"));
    }

    #[test]
    fn malformed_stored_tokens_are_rejected() {
        for bad in [
            "",
            "blake3$00",
            "argon2$00000000000000000000000000000000$00",
            "blake3$zz000000000000000000000000000000$0000000000000000000000000000000000000000000000000000000000000000",
            "blake3$00000000000000000000000000000000$00",
        ] {
            assert!(TokenHash::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_registry_refuses_unknown_operators_and_bad_tokens_and_accepts_plain_for_now() {
        let reg = Registry::new(&[
            OperatorEntry::with_token("alice", "a-secret", "better").unwrap(),
            OperatorEntry {
                id: "bob".into(),
                token_hash: None,
                token: Some("b-secret".into()),
                proficiency: "okay".into(),
            },
        ])
        .unwrap();
        assert_eq!(
            reg.authenticate("alice", "a-secret").unwrap().proficiency,
            "better"
        );
        assert_eq!(
            reg.authenticate("alice", "b-secret").unwrap_err(),
            "bad token"
        );
        assert!(reg.authenticate("bob", "b-secret").is_ok());
        assert!(
            reg.authenticate("mallory", "x")
                .unwrap_err()
                .contains("unknown")
        );
        let twice = OperatorEntry::with_token("a", "t", "").unwrap();
        assert!(Registry::new(&[twice.clone(), twice]).is_err());
        let none = OperatorEntry {
            id: "c".into(),
            token_hash: None,
            token: None,
            proficiency: String::new(),
        };
        assert!(Registry::new(&[none]).is_err());
    }
}
