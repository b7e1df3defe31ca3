#!/usr/bin/env bash
# Builds the corral container image on this machine without pulling anything from a registry.
#
#   deploy/build-images.sh [--release] [--no-build] [--no-strip] [--tag NAME:TAG]
#   deploy/build-images.sh --check      # only compare deploy/Dockerfile with Dockerfile.multistage
#
# 1. checks that deploy/Dockerfile and deploy/Dockerfile.multistage agree on every runtime
#    instruction of their final stage (fails on drift);
# 2. builds the corral binary: `cargo build --workspace --all-targets` (the debug build CI makes
#    anyway), or `cargo build --release --locked --bin corral` with --release;
# 3. assembles a root filesystem in target/image/rootfs: the binary (debug info stripped unless
#    --no-strip), exactly the shared libraries `ldd` lists for it, at their paths, with the
#    dynamic loader, /etc/passwd and /etc/group with the unprivileged user corral (10001),
#    /etc/nsswitch.conf, /tmp, the CA certificates if this host has them, and config/ in
#    /etc/corral; checks that every library the binary links directly comes from a package
#    Dockerfile.multistage installs;
# 4. builds deploy/Dockerfile (FROM scratch) on it, tagged corral:latest and corral:<git sha>,
#    and runs the image once (`corral --version`).
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scratch_file="$repo/deploy/Dockerfile"
multistage_file="$repo/deploy/Dockerfile.multistage"
image="corral"
uid=10001

profile="debug"
build=1
strip_debug=1
check_only=0
extra_tags=()

say() { printf 'build-images: %s\n' "$*" >&2; }
die() { printf 'build-images: error: %s\n' "$*" >&2; exit 1; }

usage() {
  sed -n '2,20p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
}

while [ $# -gt 0 ]; do
  case "$1" in
    --release) profile="release" ;;
    --no-build) build=0 ;;
    --no-strip) strip_debug=0 ;;
    --check) check_only=1 ;;
    --tag)
      [ $# -ge 2 ] || die "--tag needs NAME:TAG"
      extra_tags+=("$2")
      shift
      ;;
    -h | --help) usage; exit 0 ;;
    *) die "unknown option '$1' (see --help)" ;;
  esac
  shift
done

# The final stage of a Dockerfile: every line after its last FROM, continuation lines joined.
final_stage() {
  awk '
    /^[[:space:]]*FROM[[:space:]]/ { n = 0; next }
    {
      line = $0
      if (joined != "") { line = joined " " line; joined = "" }
      if (line ~ /\\[[:space:]]*$/) { sub(/\\[[:space:]]*$/, "", line); joined = line; next }
      lines[n++] = line
    }
    END { for (i = 0; i < n; i++) print lines[i] }
  ' "$1"
}

# The runtime instructions of the final stage, whitespace-normalised, in order.
runtime_instructions() {
  final_stage "$1" |
    grep -E '^[[:space:]]*(ARG|LABEL|ENV|USER|WORKDIR|EXPOSE|VOLUME|STOPSIGNAL|HEALTHCHECK|ENTRYPOINT|CMD)([[:space:]]|$)' |
    sed -E 's/^[[:space:]]+//; s/[[:space:]]+$//; s/[[:space:]]+/ /g' || true
}

check_sync() {
  local a b
  [ -f "$scratch_file" ] || die "missing $scratch_file"
  [ -f "$multistage_file" ] || die "missing $multistage_file"
  a="$(runtime_instructions "$scratch_file")"
  b="$(runtime_instructions "$multistage_file")"
  [ -n "$a" ] || die "no runtime instruction found in $scratch_file"
  if [ "$a" != "$b" ]; then
    say "runtime instructions differ between the two Dockerfiles (< Dockerfile, > Dockerfile.multistage):"
    diff <(printf '%s\n' "$a") <(printf '%s\n' "$b") >&2 || true
    die "deploy/Dockerfile and deploy/Dockerfile.multistage have drifted apart: make their final stages' runtime instructions identical"
  fi
  say "runtime instructions of Dockerfile and Dockerfile.multistage match ($(printf '%s\n' "$a" | wc -l) lines):"
  printf '%s\n' "$a" | sed 's/^/  /' >&2
}

# The packages the multistage runtime stage installs (its `apt-get install` list).
multistage_packages() {
  final_stage "$multistage_file" |
    grep -E 'apt-get install' |
    sed -E 's/.*apt-get install//; s/&&.*//' |
    tr ' ' '\n' | grep -Ev '^(-|$)' || true
}

# Every library the binary links directly (DT_NEEDED) must come from a package the multistage
# runtime installs: a new -sys dependency shows up here before it breaks the slim image.
check_linked_packages() {
  local bin="$1" lib path pkg missing=() listed
  if ! command -v dpkg >/dev/null || ! command -v readelf >/dev/null; then
    say "dpkg or readelf not found: skipping the check of the multistage runtime packages"
    return 0
  fi
  listed="$(multistage_packages)"
  [ -n "$listed" ] || die "found no 'apt-get install' package list in the final stage of $multistage_file"
  while read -r lib; do
    path="$(ldd "$bin" | awk -v l="$lib" '$1 == l && $2 == "=>" { print $3 }')"
    if [ -z "$path" ]; then
      path="$(ldd "$bin" | awk -v l="$lib" '$1 ~ ("/" l "$") { print $1 }')"
    fi
    [ -n "$path" ] || die "ldd does not resolve $lib, which $bin needs"
    pkg="$(dpkg -S "$path" 2>/dev/null || dpkg -S "$(readlink -f "$path")" 2>/dev/null || true)"
    pkg="${pkg%%:*}"
    if [ -z "$pkg" ]; then
      say "no Debian package owns $path ($lib): not checked against the multistage runtime"
      continue
    fi
    if ! printf '%s\n' "$listed" | grep -qx "$pkg"; then
      missing+=("$pkg ($lib)")
    fi
  done < <(readelf -d "$bin" | sed -n 's/.*(NEEDED).*\[\(.*\)\].*/\1/p')
  if [ ${#missing[@]} -gt 0 ]; then
    die "the binary links libraries from packages Dockerfile.multistage's runtime stage does not install: ${missing[*]}"
  fi
  say "every directly linked library comes from a package the multistage runtime installs"
}

check_sync
if [ "$check_only" -eq 1 ]; then
  if [ -x "$repo/target/debug/corral" ]; then
    check_linked_packages "$repo/target/debug/corral"
  fi
  exit 0
fi

command -v docker >/dev/null || die "docker not found"
docker info >/dev/null 2>&1 || die "the Docker engine does not answer (docker info failed)"

cd "$repo"
if [ "$build" -eq 1 ]; then
  if [ "$profile" = "release" ]; then
    say "cargo build --release --locked --bin corral"
    cargo build --release --locked --bin corral
  else
    say "cargo build --workspace --all-targets"
    cargo build --workspace --all-targets
  fi
fi
bin="$repo/target/$profile/corral"
[ -x "$bin" ] || die "$bin not found: build it first (or drop --no-build)"
check_linked_packages "$bin"

ctx="$repo/target/image"
rootfs="$ctx/rootfs"
say "assembling the root filesystem in ${ctx#"$repo"/}"
rm -rf "$ctx"
mkdir -p "$rootfs/usr/local/bin" "$rootfs/etc/corral" "$rootfs/tmp" "$ctx/state"
chmod 1777 "$rootfs/tmp"
if [ "$strip_debug" -eq 1 ] && command -v objcopy >/dev/null; then
  objcopy --strip-debug "$bin" "$rootfs/usr/local/bin/corral"
else
  cp "$bin" "$rootfs/usr/local/bin/corral"
fi
chmod 0755 "$rootfs/usr/local/bin/corral"

# Exactly what ldd lists: `name => /path (addr)`, the loader as `/path (addr)`; the vDSO has
# no file. Copied as regular files at the paths the loader will look them up by.
ldd_out="$(ldd "$bin")" || die "ldd $bin failed"
if grep -q 'not found' <<<"$ldd_out"; then
  die "ldd cannot resolve every library of $bin: $(grep 'not found' <<<"$ldd_out" | tr -s ' \t' ' ')"
fi
libs=0
while read -r lib; do
  [ -e "$lib" ] || die "ldd lists $lib but it does not exist"
  mkdir -p "$rootfs$(dirname "$lib")"
  cp -L "$lib" "$rootfs$lib"
  libs=$((libs + 1))
done < <(awk '$2 == "=>" && $3 ~ /^\// { print $3; next } $1 ~ /^\// { print $1 }' <<<"$ldd_out" | sort -u)
grep -q . < <(find "$rootfs" -name 'ld-linux*' -print) || die "the dynamic loader is not among ldd's list"

cat >"$rootfs/etc/passwd" <<EOF
root:x:0:0:root:/root:/sbin/nologin
corral:x:$uid:$uid:corral:/var/lib/corral:/sbin/nologin
nobody:x:65534:65534:nobody:/nonexistent:/sbin/nologin
EOF
cat >"$rootfs/etc/group" <<EOF
root:x:0:
corral:x:$uid:
nogroup:x:65534:
EOF
printf 'passwd: files\ngroup: files\nhosts: files dns\n' >"$rootfs/etc/nsswitch.conf"
if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
  mkdir -p "$rootfs/etc/ssl/certs"
  cp -L /etc/ssl/certs/ca-certificates.crt "$rootfs/etc/ssl/certs/"
else
  say "no /etc/ssl/certs/ca-certificates.crt on this host: the image has no CA certificates"
fi
cp -R "$repo/config/." "$rootfs/etc/corral/"
mkdir -p "$ctx/state/data" "$ctx/state/spool" "$ctx/state/state"

sha="$(git -C "$repo" rev-parse --short HEAD 2>/dev/null || echo unknown)"
version="$(sed -n 's/^version = "\(.*\)"/\1/p' "$repo/Cargo.toml" | head -n 1)"
tags=(-t "$image:latest")
if [ "$sha" != "unknown" ]; then tags+=(-t "$image:$sha"); fi
for t in "${extra_tags[@]+"${extra_tags[@]}"}"; do tags+=(-t "$t"); done
say "docker build -f deploy/Dockerfile ${tags[*]} (profile $profile, $libs shared libraries)"
docker build --quiet -f "$scratch_file" "${tags[@]}" \
  --build-arg "VERSION=${version:-dev}" --build-arg "REVISION=$sha" "$ctx" >/dev/null

out="$(docker run --rm "$image:latest" --version)" || die "the image does not run: docker run $image:latest --version failed"
size="$(docker image inspect "$image:latest" --format '{{.Size}}')"
say "built $image:latest${sha:+ and $image:$sha}: $out, $((size / 1024 / 1024)) MiB ($(du -sh "$rootfs/usr/local/bin/corral" | cut -f1) binary + $libs libraries)"
