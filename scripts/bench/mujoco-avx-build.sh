#!/bin/bash
# mujoco-avx-build.sh OUTDIR "CFLAGS": Debian's MuJoCo 2.2.2 source (the orig tarball of
# libmujoco-dev 2.2.2-3, hash-checked) compiled as one libmujoco.so.2.2.2 with CFLAGS, against
# Debian's libccd, qhull, tinyxml2 and lodepng, to time against the packaged library:
#   LD_LIBRARY_PATH=OUTDIR fetchrl env bench --task push
# Needs: apt-get install libccd-dev libqhull-dev libtinyxml2-dev liblodepng-dev. A measurement
# (mujoco-avx-zen3.txt), not a build the project uses.
set -euo pipefail
out=$(realpath -m "$1"); flags=$2
tarball=mujoco_2.2.2.orig.tar.gz
sha=7aad590d2ec6056f0235021e493db014784452538e45513c4c022de22d8270b0
mkdir -p "$out/obj"
cd "$out"
[ -f $tarball ] || curl -sSfL -o $tarball http://deb.debian.org/debian/pool/main/m/mujoco/$tarball
echo "$sha  $tarball" | sha256sum -c --quiet
[ -d mujoco-2.2.2 ] || tar xzf $tarball
src=$out/mujoco-2.2.2
common="-fPIC -D_GNU_SOURCE -DCCD_STATIC_DEFINE -DMUJOCO_DLL_EXPORTS -I$src/include -I$src/src -I/usr/include/libqhull_r $flags"
objs=()
: > jobs
for f in "$src"/src/{engine,render,render/glad,ui}/*.c; do
  o=obj/$(basename "$f").o; objs+=("$o"); echo "gcc -std=c11 $common -c $f -o $o" >> jobs
done
for f in "$src"/src/{user,xml}/*.cc; do
  o=obj/$(basename "$f").o; objs+=("$o"); echo "g++ -std=c++17 $common -c $f -o $o" >> jobs
done
xargs -P "$(nproc)" -I{} sh -c '{}' < jobs
g++ -shared -Wl,-soname,libmujoco.so.2.2.2 -o libmujoco.so.2.2.2 "${objs[@]}" \
  -lccd -lqhull_r -ltinyxml2 -llodepng -ldl
