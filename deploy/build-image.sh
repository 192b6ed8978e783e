#!/usr/bin/env bash
# Builds the fetchrl image on a Docker Engine that cannot pull anything: FROM scratch, holding the
# release binary, exactly the shared libraries it loads (Debian's MuJoCo 2.2.2 and its
# dependencies, glibc, libstdc++), and the Fetch assets verified against fetch-env/assets.sha256.
#
# Usage: deploy/build-image.sh [TAG]     (default fetchrl:latest; also FETCHRL_IMAGE)
#        FETCHRL_SKIP_SETUP=1 skips scripts/setup.sh (apt, assets) when they are in place.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
tag=${1:-${FETCHRL_IMAGE:-fetchrl:latest}}

docker info > /dev/null 2>&1 || { echo "build-image: no Docker Engine answers (docker info failed)" >&2; exit 1; }
[ "${FETCHRL_SKIP_SETUP:-0}" = 1 ] || scripts/setup.sh
cargo build --release --locked -p fetchrl
bin=target/release/fetchrl
assets=${FETCHRL_ASSETS:-${XDG_CACHE_HOME:-$HOME/.cache}/fetchrl/gymnasium-robotics-1.4.2}
# The binary verifies the assets against the pinned manifest before it uses them.
FETCHRL_ASSETS=$assets "$bin" env bench --task push --steps 50 --rounds 1 --json > /dev/null

root=target/image/rootfs
rm -rf target/image
mkdir -p "$root/usr/local/bin" "$root/opt/fetchrl" "$root/tmp" "$root/var/lib/fetchrl" "$root/etc"
chmod 1777 "$root/tmp"
# Debug info stays out of the image (the build keeps it for profiling).
objcopy --strip-debug "$bin" "$root/usr/local/bin/fetchrl"

# Every shared object the loader resolves for the binary, the loader itself included, at the
# path it resolves to (symlinks followed).
ldd "$bin" | awk '/=> \//{print $3} /^\t\/[^ ]+ \(/{print $1}' | sort -u | while read -r lib; do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
test -e "$root/lib64/ld-linux-x86-64.so.2" || { echo "build-image: the ELF loader was not found by ldd" >&2; exit 1; }

cp -r "$assets" "$root/opt/fetchrl/assets"
# glibc looks these up for name resolution and user names; Docker fills in hosts and resolv.conf.
printf 'root:x:0:0:root:/root:/usr/local/bin/fetchrl\n' > "$root/etc/passwd"
printf 'root:x:0:\n' > "$root/etc/group"
printf 'hosts: files dns\n' > "$root/etc/nsswitch.conf"

# The shared token of the stack's gRPC port (compose mounts it as a secret). Kept if present.
if [ ! -s deploy/secrets/token ]; then
  mkdir -p deploy/secrets
  (umask 077; od -An -N32 -tx1 /dev/urandom | tr -d ' \n' > deploy/secrets/token)
  echo "build-image: new gRPC token in deploy/secrets/token"
fi

commit=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
docker build --label "org.opencontainers.image.revision=$commit" \
  -t "$tag" -f deploy/Dockerfile target/image/rootfs > target/image/build.log 2>&1 \
  || { cat target/image/build.log >&2; exit 1; }
# The image runs: its binary finds its libraries, loads a model and verifies the assets.
docker run --rm "$tag" env bench --task push --steps 50 --rounds 1 --json > /dev/null
size=$(docker image inspect -f '{{.Size}}' "$tag")
echo "build-image: $tag ($((size / 1000000)) MB, commit $commit)"
