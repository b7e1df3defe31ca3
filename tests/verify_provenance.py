#!/usr/bin/env python3
"""Independent verifier of a corral dataset's provenance (docs/dataset-format.md §11), using only
the PyPI packages `mcap` and `cryptography` (`pip install mcap cryptography`). It shares no code
with the Rust crates, nor with clients/python: the signed statements are decoded here by hand,
from the byte layout of docs/protocol.md sections 3 and 4, so it checks the contract rather than
the implementation.

Usage:
    python3 tests/verify_provenance.py DATASET_DIR_OR_SHARD [--coordinator-key HEX_OR_FILE ...]
                                       [--site-key HEX_OR_FILE ...] [--expect-episodes N]
                                       [--expect-failures N]
    python3 tests/verify_provenance.py --self-test

A key is 64 hex digits, a file holding them, or a keys file (`corral keys show ROLE --json`:
`{"role", "keys": [{"key", "valid_from_ns", "valid_until_ns"}], "rotations": [hex, ...]}`),
which gives each key's window. A bare key is valid at all times.

It reads the `episode/<id>` metadata record of every shard (those manifest.json lists, and any
`episodes-*.mcap` it does not list yet, §1; an unfinished shard linearly, up to its torn tail,
§6) and checks, for an episode with a `provenance` tag (§11.3):

  1. the grant verifies under its signer (`grant_signature`); with --coordinator-key, that
     signer is one of those keys or one they handed over to along the tag's `rotations` (and
     the keys files' own rotations) (`grant_signer`), and its window covers the grant's
     `issued_at_ns` (`grant_window`);
  2. the worker's statement verifies under its signer (`statement_signature`), which is the
     grant's `worker_key` (`worker_key`), for the grant's worker (`worker_id`); `worker_keys` is
     signed by the grant's signer (`worker_keys_signature`) and lists that key for that worker
     with a window covering `issued_at_ns` (`worker_keys`);
  3. the statement's content hash is the episode's `content_hash` tag (`content_hash`); its
     episode id is `{session}-e{index:03}` of the grant's session, with the index below
     `max_episodes` (`episode_index`); the tags `episode_id`, `operator_id`, `proficiency`,
     `session_id`, `worker_id`, `task_id`, `embodiment`, `lockstep`, `control_rate_hz` and
     `seed` (= seed_base + index) equal the grant's (`tag <name>`);
  4. the receipt verifies under the grant's `archiver_key` (`receipt_signature`), states the
     episode's content hash (`receipt_content_hash`), its episode and the grant's session,
     operator, task and embodiment (`receipt_tags`), and `quarantined` as the episode's
     `validation` tag says (`receipt_validation`).

For an episode with a `derivation` tag: the record verifies under its signer
(`derivation_signature`), one of the --site-key keys if any are given (`site_key`); its content
hash and episode id are the episode's (`derivation_content_hash`, `derivation_episode_id`); the
parent's provenance is there (`parent_unsigned`), is for `parent_episode_id`, and passes checks
1, 2 and 4 with `parent_content_hash` as the content hash (`parent <check>`). An episode with
neither tag fails as `unsigned`.

What it does not do: it does not recompute the content hash from the episode's steps (§5). It
trusts the `content_hash` tag and checks that the signed statements are about that hash; the
Rust reader and tests/read_dataset.py check that the stored steps hash to the tag. For the same
reason an episode that `corral dataset merge` renamed (§4.3) is checked against the old id and
hash of its `source` tag, without proving that its record with the old id put back has that
hash.

It prints one line per failing episode naming the failed checks (`check: detail`), then a
summary. Exits 1 if the number of failing episodes is not --expect-failures (default 0), or the
number of episodes is not --expect-episodes when given.

`--self-test` checks the worked example of §11.4 (the ```json provenance-example``` block of
docs/dataset-format.md): every signature verifies under the keys of the documented seeds, the
statement's content hash is 32 × 5a, the checks above pass on it, and each fails, by name, when
one byte of a signature, a tag or a key window is changed.
"""

import argparse
import json
import os
import pathlib
import re
import struct
import sys

try:
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
    from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat
    from mcap.reader import make_reader
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader
except ImportError as e:  # pragma: no cover - a setup problem, not a dataset problem
    sys.exit(f"verify_provenance: {e}; pip install mcap cryptography")

# Prefixes of the bytes each signature covers (docs/protocol.md sections 5.2, 5.6 and 5.9).
GRANT_DOMAIN = b"corral/v3 session grant\n"
RECEIPT_DOMAIN = b"corral/v3 commit receipt\n"
STATEMENT_DOMAIN = b"corral/v3 episode statement\n"
WORKER_KEYS_DOMAIN = b"corral/v3 worker keys\n"
ROTATION_DOMAIN = b"corral/v3 key rotation\n"
DERIVATION_DOMAIN = b"corral/v3 derivation\n"

# `EpisodeOutcome` in declaration order (protocol section 4): the tag is the index.
EPISODE_OUTCOMES = ["Success", "Failure", "Truncated", "Aborted"]
EPISODE_PREFIX = "episode/"
SHARD_NAME = re.compile(r"^episodes-\d+\.mcap$")
MCAP_MAGIC = b"\x89MCAP0\r\n"
U64_LIMIT = 1 << 64
DATASET_FORMAT_MD = pathlib.Path(__file__).resolve().parents[1] / "docs" / "dataset-format.md"


class Malformed(Exception):
    """Bytes or JSON that are not what the format says."""


class BadArguments(Exception):
    """A key argument that is neither a key nor a keys file."""


# --- the byte layout of docs/protocol.md section 3 ------------------------------------------------


class Reader:
    """Reads the encoding of protocol section 3: little-endian fixed-width integers, `u64`
    lengths, `u32` enum tags, `Option` as a 0/1 byte, `[u8; 32]` raw."""

    def __init__(self, data):
        self.data = data
        self.at = 0

    def take(self, n):
        if n > len(self.data) - self.at:
            raise Malformed(f"truncated: {n} bytes wanted at offset {self.at} of {len(self.data)}")
        chunk = self.data[self.at:self.at + n]
        self.at += n
        return chunk

    def uint(self, size):
        return int.from_bytes(self.take(size), "little")

    def u32(self):
        return self.uint(4)

    def u64(self):
        return self.uint(8)

    def f64(self):
        return struct.unpack("<d", self.take(8))[0]

    def bool(self):
        value = self.take(1)[0]
        if value > 1:
            raise Malformed(f"bool {value} at offset {self.at - 1}")
        return value == 1

    def option(self, read):
        tag = self.take(1)[0]
        if tag > 1:
            raise Malformed(f"option tag {tag} at offset {self.at - 1}")
        return read() if tag == 1 else None

    def string(self):
        raw = self.take(self.u64())
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise Malformed(f"invalid UTF-8: {e}") from None

    def key(self):
        return self.take(32)

    def byte_vec(self):
        return self.take(self.u64())

    def vec(self, read, min_size):
        n = self.u64()
        if n > (len(self.data) - self.at) // min_size:
            raise Malformed(f"a count of {n} cannot fit in the {len(self.data) - self.at} bytes left")
        return [read() for _ in range(n)]

    def variant(self, names):
        tag = self.u32()
        if tag >= len(names):
            raise Malformed(f"no variant {tag} of {names}")
        return names[tag]


def read_signed(r, read_value):
    """A `Signed…` struct: the value, the signer's key, the signature (`Vec<u8>`). Keeps the
    value's bytes as they are: the signature covers `DOMAIN ‖ value bytes` (§11.1)."""
    start = r.at
    value = read_value(r)
    value_bytes = r.data[start:r.at]
    signer = r.key()
    signature = r.byte_vec()
    return {"value": value, "value_bytes": value_bytes, "signer": signer, "signature": signature}


def read_grant(r):
    """`SessionGrant` (protocol section 4, "Signed statements")."""
    grant = {name: r.string() for name in
             ("operator_id", "proficiency", "session_id", "worker_id", "task_id", "embodiment")}
    grant["seed_base"] = r.u64()
    grant["max_episodes"] = r.u32()
    grant["lockstep"] = r.bool()
    grant["control_rate_hz"] = r.f64()
    grant["limits"] = {"ends_at_ns": r.u64(), "grace_s": r.f64(), "warn_at_ns": r.u64()}
    for name in ("env_options_hash", "capability_hash", "event_key_hash", "archiver_key", "worker_key"):
        grant[name] = r.key()
    grant["issued_at_ns"] = r.u64()
    grant["expires_at_ns"] = r.u64()
    return grant


def read_statement(r):
    """`EpisodeStatement`, whose grant is a whole `SignedGrant`."""
    return {
        "episode_id": r.string(),
        "episode_index": r.u32(),
        "worker_id": r.string(),
        "content_hash": r.key(),
        "grant": read_signed(r, read_grant),
        "signed_at_ns": r.u64(),
    }


def read_worker_key(r):
    return {
        "worker_id": r.string(),
        "key": r.key(),
        "valid_from_ns": r.u64(),
        "valid_until_ns": r.option(r.u64),
        "bound_by": r.string(),
    }


def read_worker_key_list(r):
    # A WorkerKey is at least 57 bytes: two empty strings, the key, valid_from_ns, None.
    return {"issued_at_ns": r.u64(), "keys": r.vec(lambda: read_worker_key(r), 57)}


def read_rotation(r):
    return {"old": r.key(), "new": r.key(), "at_ns": r.u64()}


def read_receipt(r):
    receipt = {name: r.string() for name in ("episode_id", "session_id", "operator_id", "task_id", "embodiment")}
    receipt["outcome"] = r.variant(EPISODE_OUTCOMES)
    receipt["success"] = r.bool()
    receipt["length"] = r.u32()
    receipt["content_hash"] = r.key()
    receipt["quarantined"] = r.bool()
    receipt["at_ns"] = r.u64()
    return receipt


def read_derivation(r):
    """`Derivation` (dataset-format.md §11.2)."""
    return {
        "episode_id": r.string(),
        "content_hash": r.key(),
        "parent_episode_id": r.string(),
        "parent_content_hash": r.key(),
        "transform": r.string(),
        "seed": r.u64(),
        "tool": r.string(),
        "at_ns": r.u64(),
    }


def decode_signed_hex(text, read_value, what):
    """A `Signed…` struct from the lowercase hex of its encoding; nothing may follow it."""
    if not isinstance(text, str) or not re.fullmatch(r"(?:[0-9a-f]{2})*", text):
        raise Malformed(f"{what}: not lowercase hex")
    r = Reader(bytes.fromhex(text))
    try:
        signed = read_signed(r, read_value)
    except Malformed as e:
        raise Malformed(f"{what}: {e}") from None
    if r.at != len(r.data):
        raise Malformed(f"{what}: {len(r.data) - r.at} bytes after the end")
    return signed


# --- signatures and keys ---------------------------------------------------------------------------


def ed25519_verifies(key, signature, data):
    """Ed25519 by `cryptography`: a 32-byte key and a 64-byte signature over `data`."""
    if len(key) != 32 or len(signature) != 64:
        return False
    try:
        Ed25519PublicKey.from_public_bytes(bytes(key)).verify(bytes(signature), bytes(data))
    except (InvalidSignature, ValueError):
        return False
    return True


def signature_holds(signed, domain):
    return ed25519_verifies(signed["signer"], signed["signature"], domain + signed["value_bytes"])


def public_key(seed):
    return Ed25519PrivateKey.from_private_bytes(seed).public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)


def short(key):
    return bytes(key).hex()[:16] + "…"


class Trust:
    """The keys given for one role: each key's window [valid_from_ns, valid_until_ns), None
    for an open end, and the rotations of its keys files."""

    def __init__(self, role):
        self.role = role
        self.windows = {}
        self.rotations = []

    def __bool__(self):
        return bool(self.windows)

    def add(self, spec):
        """64 hex digits, a file holding them, or a keys file (JSON)."""
        text = spec
        if not re.fullmatch(r"[0-9a-fA-F]{64}", spec.strip()):
            try:
                text = pathlib.Path(spec).read_text(encoding="utf-8")
            except OSError as e:
                raise BadArguments(f"--{self.role}-key {spec}: neither 64 hex digits nor a readable file ({e})")
        if re.fullmatch(r"\s*[0-9a-fA-F]{64}\s*", text):
            self._window(bytes.fromhex(text.strip()), 0, None)
            return
        try:
            self.add_keys_file(json.loads(text))
        except BadArguments as e:
            raise BadArguments(f"--{self.role}-key {spec}: {e}") from None
        except (ValueError, KeyError, TypeError, AttributeError, Malformed) as e:
            raise BadArguments(f"--{self.role}-key {spec}: not a key nor a keys file ({type(e).__name__}: {e})")

    def add_keys_file(self, keys_file):
        """A parsed keys file: {"role", "keys": [{"key", "valid_from_ns", "valid_until_ns"}],
        "rotations": [hex of a SignedRotation, ...]}."""
        if keys_file.get("role", self.role) != self.role:
            raise BadArguments(f"a keys file of role {keys_file['role']!r}")
        for entry in keys_file["keys"]:
            until = entry.get("valid_until_ns")
            self._window(bytes.fromhex(entry["key"]), int(entry["valid_from_ns"]), None if until is None else int(until))
        for rotation in keys_file.get("rotations", []):
            self.rotations.append(decode_signed_hex(rotation, read_rotation, "rotation"))

    def _window(self, key, valid_from, valid_until):
        if len(key) != 32:
            raise BadArguments(f"--{self.role}-key: a key of {len(key)} bytes")
        self.windows[key] = [valid_from, valid_until]

    def reachable(self, rotations):
        """The windows of the given keys and of every key they handed over to along
        `rotations` (and this role's keys files' rotations), whatever their order: a rotation
        counts if its retired key is reached, signed it, and was valid at its `at_ns`; the
        retired key's window then ends at `at_ns`, the new key's starts there."""
        windows = {key: list(window) for key, window in self.windows.items()}
        valid = [rot for rot in list(self.rotations) + list(rotations)
                 if rot["signer"] == rot["value"]["old"] and signature_holds(rot, ROTATION_DOMAIN)]
        changed = True
        while changed:  # each pass adds a key or shortens a window: it ends
            changed = False
            for rot in valid:
                old, new, at_ns = rot["value"]["old"], rot["value"]["new"], rot["value"]["at_ns"]
                if old not in windows:
                    continue
                window = windows[old]
                if at_ns < window[0] or (window[1] is not None and at_ns > window[1]):
                    continue  # dated outside the retired key's own window
                if window[1] is None or window[1] > at_ns:
                    window[1] = at_ns
                    changed = True
                if new not in windows:
                    windows[new] = [at_ns, None]
                    changed = True
        return windows


def covers(window, at_ns):
    valid_from, valid_until = window
    return valid_from <= at_ns and (valid_until is None or at_ns < valid_until)


# --- the checks of §11.3 --------------------------------------------------------------------------


def check_provenance(tag_text, content_hash, coordinators, tags=None, episode_id=None):
    """Checks 1, 2 and 4 of §11.3 on a `provenance` tag (its JSON text), and check 3 without
    recomputing the hash when the episode's metadata `tags` are given. `content_hash` (bytes)
    is what the statements must be about, `episode_id` the id they must name. Returns
    (problems as (check, detail) pairs, the grant's signer or None)."""
    problems = []

    def fail(check, detail):
        problems.append((check, detail))

    try:
        tag = json.loads(tag_text)
        if not isinstance(tag, dict) or tag.get("format") != 1:
            raise Malformed(f"format {tag.get('format') if isinstance(tag, dict) else tag!r}, expected 1")
        signed_statement = decode_signed_hex(tag.get("statement"), read_statement, "statement")
        worker_keys = decode_signed_hex(tag.get("worker_keys"), read_worker_key_list, "worker_keys")
        receipt = decode_signed_hex(tag.get("receipt"), read_receipt, "receipt")
        if not isinstance(tag.get("rotations"), list):
            raise Malformed("rotations: not an array")
        rotations = [decode_signed_hex(t, read_rotation, "rotation") for t in tag["rotations"]]
    except (ValueError, Malformed) as e:
        fail("provenance", f"malformed: {e}")
        return problems, None

    statement = signed_statement["value"]
    signed_grant = statement["grant"]
    grant = signed_grant["value"]
    issued = grant["issued_at_ns"]

    # 1. The grant, and (with keys given) who signed it.
    if not signature_holds(signed_grant, GRANT_DOMAIN):
        fail("grant_signature", f"the grant's signature does not verify under its signer {short(signed_grant['signer'])}")
    if coordinators:
        windows = coordinators.reachable(rotations)
        window = windows.get(signed_grant["signer"])
        if window is None:
            fail("grant_signer", f"{signed_grant['signer'].hex()} is none of the given coordinator keys, "
                                 "nor handed over to from one")
        elif not covers(window, issued):
            fail("grant_window", f"the signer's window [{window[0]}, {window[1]}) does not cover "
                                 f"issued_at_ns {issued}")

    # 2. The worker's statement and the worker's key.
    if not signature_holds(signed_statement, STATEMENT_DOMAIN):
        fail("statement_signature", f"does not verify under its signer {short(signed_statement['signer'])}")
    if signed_statement["signer"] != grant["worker_key"]:
        fail("worker_key", f"signed by {short(signed_statement['signer'])}, the grant names {short(grant['worker_key'])}")
    if statement["worker_id"] != grant["worker_id"]:
        fail("worker_id", f"statement by {statement['worker_id']!r}, grant for {grant['worker_id']!r}")
    if worker_keys["signer"] != signed_grant["signer"] or not signature_holds(worker_keys, WORKER_KEYS_DOMAIN):
        fail("worker_keys_signature", f"the key list is not signed by the grant's signer {short(signed_grant['signer'])}")
    listed = [k for k in worker_keys["value"]["keys"]
              if k["worker_id"] == grant["worker_id"] and k["key"] == grant["worker_key"]]
    if not any(covers((k["valid_from_ns"], k["valid_until_ns"]), issued) for k in listed):
        windows = [(k["valid_from_ns"], k["valid_until_ns"]) for k in listed]
        fail("worker_keys", f"no key {short(grant['worker_key'])} of {grant['worker_id']!r} valid at "
                            f"issued_at_ns {issued} ({f'listed with windows {windows}' if listed else 'not listed'})")

    # 3. Content and tags (the hash as the tag states it: see the module doc).
    index = statement["episode_index"]
    if statement["content_hash"] != content_hash:
        fail("content_hash", f"statement {statement['content_hash'].hex()}, episode {content_hash.hex()}")
    expected_id = f"{grant['session_id']}-e{index:03}"
    if statement["episode_id"] != expected_id:
        fail("episode_index", f"statement for {statement['episode_id']!r}, index {index} of the grant's session is {expected_id!r}")
    if index >= grant["max_episodes"]:
        fail("episode_index", f"index {index} is not below max_episodes {grant['max_episodes']}")
    if episode_id is not None and statement["episode_id"] != episode_id:
        # The episode's own id tag, or (for a parent) the derivation's parent_episode_id.
        fail("tag episode_id" if tags is not None else "episode_id",
             f"statement for {statement['episode_id']!r}, the episode is {episode_id!r}")
    if tags is not None:
        check_tags(tags, grant, index, fail)

    # 4. The archiver's receipt.
    value = receipt["value"]
    if receipt["signer"] != grant["archiver_key"] or not signature_holds(receipt, RECEIPT_DOMAIN):
        fail("receipt_signature", f"the receipt does not verify under the grant's archiver key {short(grant['archiver_key'])}")
    # "The same content hash": the one the statements must be about (the episode's, or the
    # derivation's parent_content_hash), as for the statement above.
    if value["content_hash"] != content_hash:
        fail("receipt_content_hash", f"receipt {value['content_hash'].hex()}, episode {content_hash.hex()}")
    stated = {"episode_id": statement["episode_id"], "session_id": grant["session_id"],
              "operator_id": grant["operator_id"], "task_id": grant["task_id"], "embodiment": grant["embodiment"]}
    differing = [f"{k} {value[k]!r} != {v!r}" for k, v in stated.items() if value[k] != v]
    if differing:
        fail("receipt_tags", "; ".join(differing))
    if tags is not None:
        quarantined = tags.get("validation", "passed") == "quarantined"
        if value["quarantined"] != quarantined:
            fail("receipt_validation", f"receipt quarantined={value['quarantined']}, validation tag "
                                       f"{tags.get('validation', 'passed')!r}")
    return problems, signed_grant["signer"]


def check_tags(tags, grant, index, fail):
    """The metadata record's tags against the grant (check 3 of §11.3)."""
    for name in ("operator_id", "proficiency", "session_id", "worker_id", "task_id", "embodiment"):
        if tags.get(name) != grant[name]:
            fail(f"tag {name}", f"{tags.get(name)!r}, the grant says {grant[name]!r}")
    lockstep = "true" if grant["lockstep"] else "false"
    if tags.get("lockstep") != lockstep:
        fail("tag lockstep", f"{tags.get('lockstep')!r}, the grant says {lockstep!r}")
    try:
        rate = float(tags.get("control_rate_hz"))  # "inf" and "-inf" parse too
    except (TypeError, ValueError):
        rate = None
    if rate != grant["control_rate_hz"]:
        fail("tag control_rate_hz", f"{tags.get('control_rate_hz')!r}, the grant says {grant['control_rate_hz']!r}")
    seed = (grant["seed_base"] + index) % U64_LIMIT
    if tags.get("seed") != str(seed):
        fail("tag seed", f"{tags.get('seed')!r}, seed_base {grant['seed_base']} + index {index} is {seed}")


def renamed_source(tags):
    """The `source` tag of an episode `corral dataset merge` renamed (§4.3), or None."""
    try:
        source = json.loads(tags.get("source") or "null")
    except ValueError:
        return None
    if (isinstance(source, dict) and "augmentation" not in source
            and source.get("episode_id") not in (None, tags.get("episode_id"))):
        return source
    return None


def parse_hash(text):
    try:
        value = bytes.fromhex(text or "")
    except ValueError:
        return None
    return value if len(value) == 32 else None


def verify_episode(name, tags, coordinators, sites, seen):
    """All checks of one `episode/<id>` record. Returns (problems, origin); `seen` counts the
    coordinator and site keys that signed."""
    problems = []
    episode_id = name[len(EPISODE_PREFIX):]
    if tags.get("episode_id") != episode_id:
        problems.append(("tag episode_id", f"{tags.get('episode_id')!r} in the record named {name!r}"))
    content_hash = parse_hash(tags.get("content_hash"))
    if content_hash is None:
        problems.append(("content_hash", f"the tag {tags.get('content_hash')!r} is not 64 hex digits"))
        content_hash = b""
    provenance, derivation = tags.get("provenance"), tags.get("derivation")
    if provenance is None and derivation is None:
        return [("unsigned", "neither a provenance nor a derivation tag")], "unsigned"

    if provenance is not None:
        # A merge rename is checked as the worker recorded it: under its old id and hash.
        source = renamed_source(tags)
        stated_id, stated_hash = episode_id, content_hash
        if source is not None:
            stated_id, stated_hash = source.get("episode_id"), parse_hash(source.get("content_hash")) or b""
        found, signer = check_provenance(provenance, stated_hash, coordinators, tags=tags, episode_id=stated_id)
        problems += found
        if signer is not None:
            seen["coordinator"][signer.hex()] = seen["coordinator"].get(signer.hex(), 0) + 1

    if derivation is not None:
        problems += check_derivation(derivation, episode_id, content_hash, coordinators, sites, seen)
    return problems, "collected" if provenance is not None else "derived"


def check_derivation(tag_text, episode_id, content_hash, coordinators, sites, seen):
    """The checks of §11.3 for a derived episode."""
    problems = []
    try:
        tag = json.loads(tag_text)
        if not isinstance(tag, dict) or tag.get("format") != 1:
            raise Malformed(f"format {tag.get('format') if isinstance(tag, dict) else tag!r}, expected 1")
        record = decode_signed_hex(tag.get("record"), read_derivation, "record")
    except (ValueError, Malformed) as e:
        return [("derivation", f"malformed: {e}")]
    derivation = record["value"]
    seen["site"][record["signer"].hex()] = seen["site"].get(record["signer"].hex(), 0) + 1
    if not signature_holds(record, DERIVATION_DOMAIN):
        problems.append(("derivation_signature", f"does not verify under its signer {short(record['signer'])}"))
    if sites and record["signer"] not in sites.reachable([]):
        problems.append(("site_key", f"{record['signer'].hex()} is none of the given site keys"))
    if derivation["content_hash"] != content_hash:
        problems.append(("derivation_content_hash", f"record {derivation['content_hash'].hex()}, episode {content_hash.hex()}"))
    if derivation["episode_id"] != episode_id:
        problems.append(("derivation_episode_id", f"record for {derivation['episode_id']!r}"))
    parent = tag.get("parent_provenance")
    if parent is None:
        problems.append(("parent_unsigned", f"no provenance of the parent {derivation['parent_episode_id']!r}"))
        return problems
    if not isinstance(parent, str):
        return problems + [("parent provenance", "malformed: not a JSON string")]
    found, signer = check_provenance(parent, derivation["parent_content_hash"], coordinators,
                                     episode_id=derivation["parent_episode_id"])
    if signer is not None:
        seen["coordinator"][signer.hex()] = seen["coordinator"].get(signer.hex(), 0) + 1
    return problems + [(f"parent {check}", detail) for check, detail in found]


# --- reading the dataset ----------------------------------------------------------------------------


def shard_paths(path):
    """The shards manifest.json lists, then any it does not list yet (§1), and the episode ids
    the manifest lists in each (None for a shard given alone)."""
    if os.path.isfile(path):
        return [path], None
    manifest_path = os.path.join(path, "manifest.json")
    if not os.path.isfile(manifest_path):
        raise Malformed(f"{path}: no manifest.json")
    with open(manifest_path, encoding="utf-8") as f:
        manifest = json.load(f)
    if manifest.get("format") != "corral-dataset" or manifest.get("format_version") != 1:
        raise Malformed(f"{manifest_path}: not a corral-dataset of format_version 1")
    listed = [s["file"] for s in manifest["shards"]]
    extra = sorted(n for n in os.listdir(path) if SHARD_NAME.match(n) and n not in listed)
    episodes = {os.path.join(path, s["file"]): [e["episode_id"] for e in s["episodes"]] for s in manifest["shards"]}
    return [os.path.join(path, n) for n in listed + extra], episodes


def episode_records(path):
    """The `episode/<id>` metadata records of a shard, as (name, tags). A finished shard is read
    through its summary (`make_reader(f).iter_metadata()`); one without footer linearly, up to
    the first record that is cut off or does not parse (its torn tail, §6)."""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        finished = False
        if size >= 2 * len(MCAP_MAGIC):
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            finished = f.read() == MCAP_MAGIC
        f.seek(0)
        if finished:
            records = list(make_reader(f).iter_metadata())
        else:
            records = []
            try:
                for record in StreamReader(f).records:
                    if isinstance(record, Metadata):
                        records.append(record)
            except Exception:  # noqa: BLE001 - the torn tail of an unfinished shard
                pass
    return [(r.name, dict(r.metadata)) for r in records if r.name.startswith(EPISODE_PREFIX)]


def verify_dataset(path, coordinators, sites):
    """Every episode of the dataset: returns (results as (episode id, origin, problems), seen
    keys). An episode the manifest lists in a shard that does not hold it (a corrupt shard, §1)
    is a result of origin "missing"."""
    seen = {"coordinator": {}, "site": {}}
    results = []
    shards, listed = shard_paths(path)
    for shard in shards:
        found = set()
        for name, tags in episode_records(shard):
            problems, origin = verify_episode(name, tags, coordinators, sites, seen)
            results.append((name[len(EPISODE_PREFIX):], origin, problems))
            found.add(name[len(EPISODE_PREFIX):])
        for episode_id in (listed or {}).get(shard, []):
            if episode_id not in found:
                results.append((episode_id, "missing", [("missing", f"the manifest lists it in {shard}, which does not hold it")]))
    return results, seen


def report(results, seen, coordinators, sites):
    """Prints one line per failing episode, then the summary; returns the number failing."""
    failing = [(episode_id, problems) for episode_id, _, problems in results if problems]
    for episode_id, problems in failing:
        print(f"FAIL {episode_id}: " + "; ".join(f"{check}: {detail}" for check, detail in problems))
    origins = {o: sum(1 for _, origin, _ in results if origin == o) for o in ("collected", "derived", "unsigned", "missing")}
    present = len(results) - origins["missing"]
    missing = f", {origins['missing']} listed in the manifest but missing" if origins["missing"] else ""
    print(f"{present} episodes: {len(results) - len(failing)} verified, {len(failing) - origins['missing']} failed "
          f"({origins['collected']} collected, {origins['derived']} derived, {origins['unsigned']} unsigned){missing}")
    for role in ("coordinator", "site"):
        for key, n in sorted(seen[role].items()):
            print(f"  {role} key {key}: {n} episodes")
    if not coordinators and seen["coordinator"]:
        print("NOT ANCHORED: no --coordinator-key given: the signatures hold, but nothing shows whose "
              "keys signed the grants")
    if not sites and seen["site"]:
        print("NOT ANCHORED: no --site-key given: nothing shows whose keys signed the derivation records")
    return len(failing)


# --- the self-test: the worked example of §11.4 -------------------------------------------------

# The documented seeds (docs/protocol.md section 7) and the example's values, as the prose of
# protocol §7 states them (not read from the example, so that a wrong example fails).
COORDINATOR_SEED, ARCHIVER_SEED, WORKER_SEED, SUCCESSOR_SEED = (bytes([b]) * 32 for b in (1, 2, 3, 4))
EXAMPLE_HASH = b"\x5a" * 32
EXAMPLE_TAGS = {
    "episode_id": "s1-e000",
    "operator_id": "alice",
    "proficiency": "better",
    "session_id": "s1",
    "worker_id": "w1",
    "task_id": "pendulum-swingup",
    "embodiment": "pendulum",
    "lockstep": "false",
    "control_rate_hz": "50.0",
    "seed": "1000",
    "content_hash": EXAMPLE_HASH.hex(),
    "validation": "passed",
}


def example_block():
    """The ```json provenance-example``` block of docs/dataset-format.md §11.4, as JSON text."""
    lines = iter(DATASET_FORMAT_MD.read_text(encoding="utf-8").splitlines())
    for line in lines:
        if line.strip() == "```json provenance-example":
            body = []
            for line in lines:
                if line.strip().startswith("```"):
                    return "\n".join(body)
                body.append(line)
    raise AssertionError(f"no ```json provenance-example block in {DATASET_FORMAT_MD}")


def keys_of(*entries, role="coordinator"):
    """A Trust from (seed, valid_from_ns, valid_until_ns) entries, as a keys file gives them."""
    trust = Trust(role)
    trust.add_keys_file({"role": role, "rotations": [],
                         "keys": [{"key": public_key(seed).hex(), "valid_from_ns": f, "valid_until_ns": u}
                                  for seed, f, u in entries]})
    return trust


def sign_hex(seed, domain, value):
    """A `Signed…` struct's hex: `value`, the seed's public key, and its signature (64 bytes,
    u64 length first) over `domain ‖ value`."""
    signature = Ed25519PrivateKey.from_private_bytes(seed).sign(domain + value)
    return (value + public_key(seed) + (64).to_bytes(8, "little") + signature).hex()


def flip_byte(text, offset):
    """The hex `text` with the byte at `offset` changed."""
    data = bytearray(bytes.fromhex(text))
    data[offset] ^= 0x01
    return data.hex()


def self_test():
    text = example_block()
    example = json.loads(text)
    assert set(example) == {"format", "statement", "worker_keys", "rotations", "receipt"}, sorted(example)
    assert example["format"] == 1 and example["rotations"] == []

    # Every signature verifies under the key of its documented seed, on its own.
    statement = decode_signed_hex(example["statement"], read_statement, "statement")
    grant = statement["value"]["grant"]
    worker_keys = decode_signed_hex(example["worker_keys"], read_worker_key_list, "worker_keys")
    receipt = decode_signed_hex(example["receipt"], read_receipt, "receipt")
    for signed, domain, seed, what in (
        (grant, GRANT_DOMAIN, COORDINATOR_SEED, "grant"),
        (statement, STATEMENT_DOMAIN, WORKER_SEED, "statement"),
        (worker_keys, WORKER_KEYS_DOMAIN, COORDINATOR_SEED, "worker_keys"),
        (receipt, RECEIPT_DOMAIN, ARCHIVER_SEED, "receipt"),
    ):
        assert signed["signer"] == public_key(seed), what
        assert ed25519_verifies(public_key(seed), signed["signature"], domain + signed["value_bytes"]), what
        # Ed25519 is deterministic: the seed's key makes exactly the stored signature.
        assert Ed25519PrivateKey.from_private_bytes(seed).sign(domain + signed["value_bytes"]) == signed["signature"], what
        assert not ed25519_verifies(public_key(SUCCESSOR_SEED), signed["signature"], domain + signed["value_bytes"]), what
    assert statement["value"]["content_hash"] == EXAMPLE_HASH
    assert receipt["value"]["content_hash"] == EXAMPLE_HASH
    assert grant["value"]["archiver_key"] == public_key(ARCHIVER_SEED)
    assert grant["value"]["worker_key"] == public_key(WORKER_SEED)
    assert worker_keys["value"]["keys"][0]["key"] == public_key(WORKER_SEED)

    coordinator = keys_of((COORDINATOR_SEED, 0, None))

    def failed(tag, trust=coordinator, tags=EXAMPLE_TAGS, content_hash=EXAMPLE_HASH):
        found, _ = check_provenance(tag if isinstance(tag, str) else json.dumps(tag), content_hash,
                                    trust, tags=tags, episode_id=tags["episode_id"])
        return {check for check, _ in found}

    # The example passes every check, anchored and not.
    assert failed(text) == set(), failed(text)
    assert failed(text, trust=Trust("coordinator")) == set()

    # One byte of each signature changed: exactly the checks over it fail. The grant's
    # signature is inside the statement, so the statement's signature breaks with it.
    # From the end: the statement's signature, its length, the worker key, signed_at_ns.
    grant_signature_at = len(bytes.fromhex(example["statement"])) - 64 - 8 - 32 - 8 - 64
    assert bytes.fromhex(example["statement"])[grant_signature_at:grant_signature_at + 64] == grant["signature"]
    for key, offset, expected in (
        ("statement", grant_signature_at, {"grant_signature", "statement_signature"}),
        ("statement", len(bytes.fromhex(example["statement"])) - 1, {"statement_signature"}),
        ("worker_keys", len(bytes.fromhex(example["worker_keys"])) - 1, {"worker_keys_signature"}),
        ("receipt", len(bytes.fromhex(example["receipt"])) - 64, {"receipt_signature"}),
    ):
        tampered = {**example, key: flip_byte(example[key], offset)}
        assert failed(tampered) == expected, (key, offset, failed(tampered))

    # The signers' identity and windows.
    assert failed(text, trust=keys_of((SUCCESSOR_SEED, 0, None))) == {"grant_signer"}
    issued = grant["value"]["issued_at_ns"]
    assert failed(text, trust=keys_of((COORDINATOR_SEED, 0, issued))) == {"grant_window"}
    assert failed(text, trust=keys_of((COORDINATOR_SEED, issued, issued + 1))) == set()
    # A key that handed over to the example's coordinator key along the tag's rotations
    # anchors it; a rotation its old key did not sign does not.
    rotation = public_key(SUCCESSOR_SEED) + public_key(COORDINATOR_SEED) + (issued - 10).to_bytes(8, "little")
    rotated = {**example, "rotations": [sign_hex(SUCCESSOR_SEED, ROTATION_DOMAIN, rotation)]}
    assert failed(rotated, trust=keys_of((SUCCESSOR_SEED, 0, None))) == set()
    forged = {**example, "rotations": [sign_hex(COORDINATOR_SEED, ROTATION_DOMAIN, rotation)]}
    assert failed(forged, trust=keys_of((SUCCESSOR_SEED, 0, None))) == {"grant_signer"}
    # A rotation after the grant ends the old key's window before it.
    later = public_key(COORDINATOR_SEED) + public_key(SUCCESSOR_SEED) + (issued - 1).to_bytes(8, "little")
    retired = {**example, "rotations": [sign_hex(COORDINATOR_SEED, ROTATION_DOMAIN, later)]}
    assert failed(retired) == {"grant_window"}

    # The tags against the grant, the content hash and the validation verdict.
    for name, value in (("operator_id", "mallory"), ("proficiency", "expert"), ("session_id", "s2"),
                        ("worker_id", "w2"), ("task_id", "reach"), ("embodiment", "franka"),
                        ("lockstep", "true"), ("control_rate_hz", "50.5"), ("seed", "1001")):
        assert failed(text, tags={**EXAMPLE_TAGS, name: value}) == {f"tag {name}"}, name
    assert failed(text, content_hash=b"\x5b" * 32) == {"content_hash", "receipt_content_hash"}
    assert failed(text, tags={**EXAMPLE_TAGS, "validation": "quarantined"}) == {"receipt_validation"}
    # A statement about another hash, properly signed by the worker key: only its hash fails.
    assert statement["value_bytes"].count(EXAMPLE_HASH) == 1
    other = sign_hex(WORKER_SEED, STATEMENT_DOMAIN, statement["value_bytes"].replace(EXAMPLE_HASH, b"\x5b" * 32))
    assert failed({**example, "statement": other}) == {"content_hash"}
    assert failed({**example, "receipt": example["statement"]}) == {"provenance"}

    # A whole episode record, collected, then derived from it (a derivation record made here
    # with a site key of seed 32 × 05, since the document has no derivation example).
    seen = {"coordinator": {}, "site": {}}
    problems, origin = verify_episode("episode/s1-e000", {**EXAMPLE_TAGS, "provenance": text}, coordinator, Trust("site"), seen)
    assert (problems, origin) == ([], "collected"), problems
    assert seen["coordinator"] == {public_key(COORDINATOR_SEED).hex(): 1}
    assert verify_episode("episode/s1-e000", dict(EXAMPLE_TAGS), coordinator, Trust("site"), seen)[1] == "unsigned"
    # Renamed by a merge (§4.3): checked under the old id and hash of its `source` tag.
    renamed = {**EXAMPLE_TAGS, "episode_id": "s1-e000-m5a5a5a5a", "content_hash": "77" * 32, "provenance": text,
               "source": json.dumps({"dataset": "a", "episode_id": "s1-e000", "content_hash": EXAMPLE_HASH.hex()})}
    assert verify_episode("episode/s1-e000-m5a5a5a5a", renamed, coordinator, Trust("site"), seen) == ([], "collected")
    found, _ = verify_episode("episode/s1-e000-m5a5a5a5a", {**renamed, "source": None}, coordinator, Trust("site"), seen)
    assert {check for check, _ in found} == {"tag episode_id", "content_hash", "receipt_content_hash"}, found
    site_seed, child_hash = b"\x05" * 32, b"\x6b" * 32

    def string(s):
        return len(s.encode()).to_bytes(8, "little") + s.encode()

    child_id = "s1-e000~obs-noise:0.01~s0"
    value = (string(child_id) + child_hash + string("s1-e000") + EXAMPLE_HASH + string("obs-noise:0.01")
             + (0).to_bytes(8, "little") + string("corral augment 0.1.0") + (issued + 5).to_bytes(8, "little"))
    derivation = {"format": 1, "record": sign_hex(site_seed, DERIVATION_DOMAIN, value), "parent_provenance": text}
    child = {**EXAMPLE_TAGS, "episode_id": child_id, "content_hash": child_hash.hex(), "derivation": json.dumps(derivation)}
    sites = keys_of((site_seed, 0, None), role="site")

    def child_failed(tags=child, trust_sites=sites):
        found, origin = verify_episode(f"episode/{tags['episode_id']}", tags, coordinator, trust_sites, seen)
        assert origin == "derived"
        return {check for check, _ in found}

    assert child_failed() == set()
    assert child_failed(trust_sites=keys_of((SUCCESSOR_SEED, 0, None), role="site")) == {"site_key"}
    assert child_failed({**child, "content_hash": "6c" * 32}) == {"derivation_content_hash"}
    bad = {**derivation, "record": flip_byte(derivation["record"], len(bytes.fromhex(derivation["record"])) - 1)}
    assert child_failed({**child, "derivation": json.dumps(bad)}) == {"derivation_signature"}
    assert child_failed({**child, "derivation": json.dumps({**derivation, "parent_provenance": None})}) == {"parent_unsigned"}
    bad_parent = json.dumps({**example, "receipt": flip_byte(example["receipt"], len(bytes.fromhex(example["receipt"])) - 1)})
    assert child_failed({**child, "derivation": json.dumps({**derivation, "parent_provenance": bad_parent})}) == {"parent receipt_signature"}
    other_parent = value.replace(EXAMPLE_HASH, b"\x5c" * 32)
    wrong = {**derivation, "record": sign_hex(site_seed, DERIVATION_DOMAIN, other_parent)}
    assert child_failed({**child, "derivation": json.dumps(wrong)}) == {"parent content_hash", "parent receipt_content_hash"}
    wrong_id = {**derivation, "record": sign_hex(site_seed, DERIVATION_DOMAIN, value.replace(string("s1-e000"), string("s1-e001")))}
    assert child_failed({**child, "derivation": json.dumps(wrong_id)}) == {"parent episode_id"}
    print("verify_provenance: self-test OK: the §11.4 example verifies under the documented seeds' keys, "
          "and every check fails on its tampered copy")
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("path", nargs="?", help="dataset directory or one .mcap shard")
    parser.add_argument("--coordinator-key", action="append", default=[], metavar="HEX_OR_FILE")
    parser.add_argument("--site-key", action="append", default=[], metavar="HEX_OR_FILE")
    parser.add_argument("--expect-episodes", type=int)
    parser.add_argument("--expect-failures", type=int, default=0)
    parser.add_argument("--self-test", action="store_true", help="check the worked example of §11.4 and exit")
    args = parser.parse_args()
    if args.self_test:
        return self_test()
    if args.path is None:
        parser.error("a dataset path (or --self-test) is required")

    coordinators, sites = Trust("coordinator"), Trust("site")
    try:
        for spec in args.coordinator_key:
            coordinators.add(spec)
        for spec in args.site_key:
            sites.add(spec)
    except BadArguments as e:
        parser.error(str(e))
    try:
        results, seen = verify_dataset(args.path, coordinators, sites)
    except (OSError, ValueError, Malformed) as e:
        print(f"verify_provenance: cannot read {args.path}: {e}", file=sys.stderr)
        return 1
    failing = report(results, seen, coordinators, sites)
    episodes = sum(1 for _, origin, _ in results if origin != "missing")
    status = 0
    if failing != args.expect_failures:
        print(f"verify_provenance: FAILED: {failing} failing episodes, expected {args.expect_failures}")
        status = 1
    if args.expect_episodes is not None and episodes != args.expect_episodes:
        print(f"verify_provenance: FAILED: {episodes} episodes, expected {args.expect_episodes}")
        status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
