#!/usr/bin/env bash
# The compose stack over mutual TLS with the router's access control (compose.yaml +
# compose.tls.yaml), checked from outside its network, as an operator on another machine:
#   1. makes a certificate authority and the certificates in a temporary directory
#      (deploy/tls/gen-certs.sh), and makes the mounted private keys readable by the
#      containers' user (uid 10001) without making them world-readable;
#   2. starts the router, the coordinator, two workers (w1 and w2, each with its own
#      certificate) and the archiver (no bots), the router's port published on 127.0.0.1 of this
#      host;
#   3. from this host, collects 2 episodes as operator alice with alice's certificate
#      (`corral teleop --bot --connect tls/localhost:PORT --tls-dir CERTS --episodes 2`), and
#      waits until the coordinator counts them (`corral status` as alice: the same query the
#      refused clients below make, answered);
#   4. checks that clients without a certificate of the deployment get no answer: plain TCP,
#      TLS without a client certificate (a Zenoh config holding only the CA), and a certificate
#      of another authority;
#   5. stops the stack and reads the dataset out of its volume (`corral dataset info --json`,
#      `corral dataset validate`): it must hold exactly the 2 episodes, tagged alice.
# Prints a summary; exit status 0 only if every check passed. The project, its volumes and the
# temporary directory are removed on exit; the containers' logs stay in target/tls-demo/.
#
#   deploy/build-images.sh && deploy/tls-demo.sh
#
# Needs the image corral:latest (CORRAL_IMAGE), the corral binary on this host
# (target/debug/corral, or CORRAL_BIN), docker-compose, openssl and python3. The router's host
# port is a free one unless CORRAL_ROUTER_PORT says otherwise.
set -euo pipefail
export LC_ALL=C

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${CORRAL_BIN:-$repo/target/debug/corral}"
out="$repo/target/tls-demo"
project="corral-tls-demo-$$"
started_at=$SECONDS
# The identities whose keys a container mounts (compose.tls.yaml); ca-key.pem is not one.
identities=(router coordinator archiver worker-w1 worker-w2 gateway alice bob carol)

export CORRAL_IMAGE="${CORRAL_IMAGE:-corral:latest}"
export CORRAL_COMPOSE_CONFIG="corral.toml"
export CORRAL_ROUTER_PORT="${CORRAL_ROUTER_PORT:-0}" CORRAL_DASHBOARD_PORT=0 CORRAL_GATEWAY_PORT=0
# The host-side commands must not pick up a configuration of the caller's.
unset CORRAL_CONFIG CORRAL_TOKEN

say() { printf '[tls-demo %3ds] %s\n' "$((SECONDS - started_at))" "$*" >&2; }
die() { printf '[tls-demo %3ds] FAILED: %s\n' "$((SECONDS - started_at))" "$*" >&2; exit 1; }

dc() {
  docker-compose -p "$project" -f "$repo/deploy/compose.yaml" -f "$repo/deploy/compose.tls.yaml" "$@"
}

command -v docker >/dev/null || die "docker not found"
command -v docker-compose >/dev/null || die "docker-compose not found"
command -v openssl >/dev/null || die "openssl not found (gen-certs.sh needs it)"
command -v python3 >/dev/null || die "python3 not found (it reads the JSON answers)"
[ -x "$bin" ] || die "$bin not found: build corral, or point CORRAL_BIN at the binary"
docker info >/dev/null 2>&1 || die "the Docker engine does not answer (docker info failed)"
docker image inspect "$CORRAL_IMAGE" >/dev/null 2>&1 ||
  die "image $CORRAL_IMAGE not found: run deploy/build-images.sh first"

tmp="$(mktemp -d "${TMPDIR:-/tmp}/corral-tls-demo.XXXXXX")"
certs="$tmp/certs"
rm -rf "$out"
mkdir -p "$out"

cleanup() {
  local rc=$?
  set +e
  local c name
  for c in $(dc ps -q 2>/dev/null); do
    name="$(docker inspect -f '{{.Name}}' "$c" 2>/dev/null | sed 's|^/||')"
    docker logs --timestamps "$c" >"$out/${name:-$c}.log" 2>&1
  done
  dc down -v --remove-orphans >"$out/down.log" 2>&1 ||
    say "warning: 'docker-compose -p $project down -v' failed; see ${out#"$repo"/}/down.log"
  rm -rf "$tmp"
  if [ "$rc" -ne 0 ]; then
    say "the containers' logs are in ${out#"$repo"/}/"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# Polls "$@" once a second until it succeeds; fails with $2 after $1 seconds.
wait_until() {
  local limit="$1" what="$2"
  shift 2
  local deadline=$((SECONDS + limit))
  until "$@" >/dev/null 2>&1; do
    [ "$SECONDS" -lt "$deadline" ] || die "$what: not within ${limit} s"
    sleep 1
  done
}

is_healthy() { [ "$(docker inspect -f '{{.State.Health.Status}}' "$1" 2>/dev/null)" = "healthy" ]; }

# 1. Certificates. The router's certificate is valid for `router` (the compose network) and
# localhost and 127.0.0.1 (this host), gen-certs.sh's defaults.
bash "$repo/deploy/tls/gen-certs.sh" "$certs" >"$out/gen-certs.log" ||
  { cat "$out/gen-certs.log" >&2; die "gen-certs.sh failed"; }
# gen-certs.sh writes each key 0600 for its owner; the containers run as uid 10001. Each key a
# container mounts becomes 0640 for a group the containers also run with (CORRAL_CERTS_GID,
# added by compose.tls.yaml): the image's own group 10001 when we may chgrp to it (root),
# else our own group. Nothing becomes world-readable, and ca-key.pem stays 0600.
if [ "$(id -u)" -eq 0 ]; then gid=10001; else gid="$(id -g)"; fi
for id in "${identities[@]}"; do
  chgrp "$gid" "$certs/$id-key.pem"
  chmod 0640 "$certs/$id-key.pem"
done
export CORRAL_CERTS="$certs" CORRAL_CERTS_GID="$gid"
# Clients without a certificate of this deployment: TLS with only the CA, and the real CA with
# alice's certificate from another authority.
printf '{ transport: { link: { tls: { root_ca_certificate: "%s" } } } }\n' "$certs/ca.pem" >"$tmp/ca-only.json5"
bash "$repo/deploy/tls/gen-certs.sh" "$tmp/rogue" alice >/dev/null || die "gen-certs.sh (rogue authority) failed"
mkdir "$tmp/forged"
cp "$certs/ca.pem" "$tmp/forged/"
cp "$tmp/rogue/alice.pem" "$tmp/rogue/alice-key.pem" "$tmp/forged/"
say "certificates in $certs (keys 0640, group $gid); a foreign authority's alice in $tmp/forged"

# 2. The stack, without bots.
say "compose project $project: router (tls/0.0.0.0:7447, --access-control), coordinator, workers w1 and w2, archiver"
dc up -d router coordinator worker worker-w2 archiver >"$out/up.log" 2>&1 ||
  { cat "$out/up.log" >&2; die "docker-compose up failed"; }
for c in $(dc ps -q); do
  wait_until 90 "container $(docker inspect -f '{{.Name}}' "$c") healthy" is_healthy "$c"
done
hostport="$(dc port router 7447)"
port="${hostport##*:}"
[[ "$port" =~ ^[0-9]+$ ]] || die "cannot tell the router's host port (docker-compose port router 7447: '$hostport')"
endpoint="tls/localhost:$port"
say "every service healthy over TLS; the router is published at $hostport"

# The coordinator's status, asked from this host as alice.
status_as_alice() {
  "$bin" status --json --timeout-s 5 --connect "$endpoint" --tls-dir "$certs" --identity alice
}
committed() {
  python3 -c 'import json,sys; print(sum(r["committed"] for r in json.load(sys.stdin)["plan"]))'
}
committed_at_least() {
  local n
  n="$(status_as_alice | committed)" || return 1
  [ "$n" -ge "$1" ]
}

# 3. An operator on "another machine": this host, through the published port only.
say "teleop from this host: alice, certificate alice, $endpoint, 2 episodes"
set +e
teleop="$(timeout 180 "$bin" teleop --bot --operator alice --token change-me-alice \
  --connect "$endpoint" --tls-dir "$certs" --episodes 2 2>"$out/teleop.stderr")"
rc=$?
set -e
printf '%s\n' "$teleop" | tee "$out/teleop.out" >&2
[ "$rc" -eq 0 ] || die "corral teleop exited with status $rc (stderr in ${out#"$repo"/}/teleop.stderr)"
grep -Eq '^alice: 2 episodes ' <<<"$teleop" || die "corral teleop did not report alice's 2 episodes"
wait_until 60 "the coordinator counting 2 committed episodes" committed_at_least 2
counted="$(status_as_alice | committed)"
say "the coordinator answers alice over TLS: $counted episodes committed"

# 4. No certificate of this deployment, no answer. A refused client keeps retrying its link, so
# each attempt is bounded: `corral status` gives up after --timeout-s, `timeout` after 20 s.
refused() {
  local what="$1" rc answer
  shift
  set +e
  answer="$(timeout 20 "$bin" status --json --timeout-s 4 "$@" 2>"$out/refused.stderr")"
  rc=$?
  set -e
  if [ -n "$answer" ]; then
    die "$what: the coordinator answered"
  fi
  # 124: still retrying at the deadline; 1 with this message: no answer within --timeout-s.
  # Anything else (a usage error, a bad file) would prove nothing.
  if [ "$rc" -ne 124 ] && ! { [ "$rc" -eq 1 ] && grep -q 'no status from the coordinator' "$out/refused.stderr"; }; then
    cat "$out/refused.stderr" >&2
    die "$what: corral status failed for another reason (exit status $rc)"
  fi
  say "refused as expected: $what (no answer; exit status $rc)"
}
refused "plain TCP" --connect "tcp/localhost:$port"
refused "TLS without a client certificate" --connect "$endpoint" --zenoh-config "$tmp/ca-only.json5"
refused "alice's certificate from another authority" --connect "$endpoint" --tls-dir "$tmp/forged" --identity alice
# The same query with a certificate of the deployment still answers: the route was up.
status_as_alice >/dev/null || die "the coordinator no longer answers alice"
router="$(dc ps -q router)"
rejected="$(docker logs "$router" 2>&1 | grep -cE 'InvalidContentType|peer sent no certificates|invalid peer certificate' || true)"
say "the router logged $rejected refused TLS handshakes"

# A TLS link that closes and reopens shows as a worker leaving (its liveliness token goes with
# the link) while the stack runs; counted before the stop, which makes every worker leave.
coordinator="$(dc ps -q coordinator)"
flaps="$(docker logs "$coordinator" 2>&1 | grep -c 'worker left' || true)"
if [ "$flaps" -gt 0 ]; then
  say "note: the coordinator logged 'worker left' $flaps time(s) while the stack ran: TLS links closed and reopened (deploy/README.md)"
fi

# 5. The dataset, read out of its volume once the stack has stopped (the workers first: they
# deliver what they hold).
dc stop >"$out/stop.log" 2>&1 || { cat "$out/stop.log" >&2; die "docker-compose stop failed"; }
info="$(docker run --rm -v "${project}_dataset:/data:ro" "$CORRAL_IMAGE" dataset info /data --json)" ||
  die "corral dataset info failed"
printf '%s\n' "$info" >"$out/dataset-info.json"
validate="$(docker run --rm -v "${project}_dataset:/data:ro" "$CORRAL_IMAGE" dataset validate /data)" ||
  die "corral dataset validate failed: $validate"
summary="$(python3 -c '
import json, sys
d = json.load(sys.stdin)
alice = d["operators"].get("alice", 0)
print(d["episodes"], alice, d["passed"], d["quarantined"], " ".join(f"{k}={v}" for k, v in sorted(d["tasks"].items())))
' <<<"$info")" || die "cannot read the dataset summary"
read -r episodes by_alice passed quarantined tasks <<<"$summary"
[ "$episodes" -eq 2 ] || die "the dataset holds $episodes episodes, expected 2"
[ "$by_alice" -eq "$episodes" ] || die "only $by_alice of the dataset's $episodes episodes are tagged alice"

say "dataset: $validate"
cat >&2 <<EOF

TLS demo summary (project $project, router at $hostport, $((SECONDS - started_at)) s):
  operator on the host       ${teleop}
  coordinator's count        $counted episodes committed (asked as alice over TLS)
  refused without a cert     plain TCP, TLS without a client certificate, another authority's certificate
  dataset (volume)           $episodes episodes, $by_alice tagged alice, $passed passed the gate, $quarantined quarantined ($tasks)
  'worker left' while up     $flaps (TLS links that closed and reopened; 0 is the goal)
ok
EOF
