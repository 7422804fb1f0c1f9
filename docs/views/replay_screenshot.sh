#!/bin/sh
# Regenerates docs/views/replay.png: the default plate run (--rng-seed 0) replayed, as the native Rerun
# viewer shows it at the end of the timeline. Headless: Xvfb and Mesa's software Vulkan (lavapipe);
# Rerun's GL backend on llvmpipe lacks R32Float render targets. On Debian, once:
#   apt-get install -y xvfb mesa-vulkan-drivers libvulkan1
# Run from the repository root: sh docs/views/replay_screenshot.sh
set -e
work=$(mktemp -d)
kamlog run --rng-seed 0 -q -o "$work/plate.mcap"
kamlog replay "$work/plate.mcap" -o "$work/plate.rrd"
xvfb-run -a -s "-screen 0 1920x1080x24" rerun "$work/plate.rrd" --renderer vulkan \
  --window-size 1400x800 --screenshot-to docs/views/replay.png > "$work/rerun.log" 2>&1 \
  || { cat "$work/rerun.log" >&2; exit 1; }
rm -rf "$work"
echo "wrote docs/views/replay.png"
