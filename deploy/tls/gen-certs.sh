#!/usr/bin/env bash
# Makes a certificate authority and one certificate per identity for Zenoh over TLS with mutual
# authentication (mTLS). The router's access control matches each connection by the common name
# (CN) of its certificate, so the CN *is* the identity: `coordinator`, `archiver`, `gateway`,
# `admin`, `router`, `worker-<id>` for each worker, or an operator id.
#
#   deploy/tls/gen-certs.sh OUT_DIR [--router-name DNS_OR_IP]... [IDENTITY]...
#
# Writes OUT_DIR/ca.pem (+ ca-key.pem: keep it offline), and OUT_DIR/<identity>.pem +
# <identity>-key.pem for `router` and every identity given (default: coordinator archiver
# gateway admin worker-w1 worker-w2 worker-w3 alice bob carol). The router certificate is valid
# for localhost, 127.0.0.1, `router` and every --router-name (the names clients dial). Existing
# files are kept: run it again with a new identity to add one worker or operator without
# touching the others. Certificates last 825 days; there is no revocation list (deploy/README.md,
# "Revoking a certificate").
set -euo pipefail

usage() {
  sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
}

[ $# -ge 1 ] || usage
case "$1" in -h | --help | -*) usage ;; esac
out="$1"
shift
router_names=(localhost router)
router_ips=(127.0.0.1)
identities=()
while [ $# -gt 0 ]; do
  case "$1" in
    --router-name)
      [ $# -ge 2 ] || usage
      if [[ "$2" =~ ^[0-9.]+$ || "$2" == *:* ]]; then router_ips+=("$2"); else router_names+=("$2"); fi
      shift 2
      ;;
    -h | --help) usage ;;
    -*) echo "gen-certs: unknown option $1" >&2; usage ;;
    *)
      if ! [[ "$1" =~ ^[A-Za-z0-9._-]+$ ]]; then
        echo "gen-certs: identity '$1' may hold only letters, digits, '.', '_' and '-'" >&2
        exit 2
      fi
      identities+=("$1")
      shift
      ;;
  esac
done
if [ ${#identities[@]} -eq 0 ]; then
  identities=(coordinator archiver gateway admin worker-w1 worker-w2 worker-w3 alice bob carol)
fi
command -v openssl >/dev/null || { echo "gen-certs: openssl is not installed" >&2; exit 1; }

mkdir -p "$out"
umask 077
days=825

if [ ! -s "$out/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -sha256 -days 3650 \
    -subj "/CN=corral CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -keyout "$out/ca-key.pem" -out "$out/ca.pem" 2>/dev/null
  echo "gen-certs: new CA $out/ca.pem"
fi

# issue NAME SAN EXTENDED_KEY_USAGE
issue() {
  local name="$1" san="$2" eku="$3"
  if [ -s "$out/$name.pem" ]; then
    echo "gen-certs: kept $out/$name.pem"
    return
  fi
  local ext
  ext="$(mktemp)"
  {
    echo "basicConstraints=critical,CA:FALSE"
    echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$eku"
    echo "subjectAltName=$san"
  } >"$ext"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -sha256 \
    -subj "/CN=$name" -keyout "$out/$name-key.pem" -out "$out/$name.csr" 2>/dev/null
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" \
    -CAcreateserial -days "$days" -sha256 -extfile "$ext" -out "$out/$name.pem" 2>/dev/null
  rm -f "$out/$name.csr" "$ext"
  echo "gen-certs: issued $out/$name.pem (CN=$name)"
}

san=""
for n in "${router_names[@]}"; do san="${san:+$san,}DNS:$n"; done
for ip in "${router_ips[@]}"; do san="$san,IP:$ip"; done
# The router both accepts links and dials other routers of a mesh.
issue router "$san" "serverAuth,clientAuth"
for id in "${identities[@]}"; do
  [ "$id" = router ] && continue
  issue "$id" "DNS:$id" "clientAuth"
done
rm -f "$out/ca.srl"
chmod 644 "$out"/*.pem
chmod 600 "$out"/*-key.pem
