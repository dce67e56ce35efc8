#!/usr/bin/env bash
# Every file type hilumi writes (base episodes, advantage and policy segments)
# read the way openpi's ALOHA converter reads them (h5py + cv2), and a raw-camera
# file written by h5py (as other ALOHA tools do) read and checked by hilumi.
# usage: dataset_interop.sh HILUMI_BINARY WORK_DIR
set -euo pipefail
bin=$1
work=$2
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work" && cd "$work"
"$bin" sim demos --count 3 --seed 5 --out base 2>/dev/null
"$bin" sim segments --count 3 --seed 6 --stream advantage --round 1 --out adv 2>/dev/null
"$bin" sim segments --count 3 --seed 7 --stream policy --round 1 --out pol 2>/dev/null
/usr/bin/python3 "$here/read_like_openpi.py" base adv pol | tee read.txt
grep -q "streams seen: \['advantage', 'base', 'policy'\]" read.txt

# The other direction: a raw (T, 224, 224, 3) RGB file with fixed-length string attributes.
mkdir raw
/usr/bin/python3 "$here/write_raw_like_aloha.py" raw/episode_raw0.hdf5
"$bin" dataset index raw
"$bin" dataset check raw
# And a defect in such a file is listed, with a non-zero exit.
mkdir rawbad
/usr/bin/python3 "$here/write_raw_like_aloha.py" rawbad/episode_raw0.hdf5 --bad-time
"$bin" dataset index rawbad
if "$bin" dataset check rawbad > check.txt; then echo "defect not found"; exit 1; fi
grep -q "/timestamp\[5\]: not strictly increasing" check.txt
echo "raw ALOHA-style file: read, indexed, defect listed"
