#!/bin/sh
# Regenerates docs/views/live.png: a run watched live in Rerun's web viewer, in headless Chromium.
# A pitcher run (12 000 iterations, burn-in 2000, --rng-seed 4) sends its view to a `rerun --serve-web`
# server; the page is photographed 15 s after the run starts (the live state) and, reloaded, once more
# after the run has ended (docs/views/live_end.png: the final status in the description).
# Needs Debian's chromium and the playwright package (its driver, not its browsers), once:
#   apt-get install -y chromium && pip install playwright
# WebGPU on SwiftShader crashes the viewer, so the page asks for WebGL.
# Run from the repository root: sh docs/views/live_screenshot.sh
set -e
work=$(mktemp -d)
web=${WEB_PORT:-9090}
grpc=${GRPC_PORT:-9877}
# The binary itself, not the `rerun` wrapper script: killing the wrapper left the server holding its ports.
viewer=$(python -c 'import pathlib, rerun_cli; print(pathlib.Path(rerun_cli.__file__).with_name("rerun"))')
"$viewer" --serve-web --web-viewer-port "$web" --port "$grpc" > "$work/rerun.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null; wait $server 2>/dev/null || true; rm -rf "$work"' EXIT
sleep 3
python - "$web" "$grpc" "$work" <<'EOF'
import subprocess, sys, time
from playwright.sync_api import sync_playwright

web, grpc, work = sys.argv[1:4]
url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{grpc}%2Fproxy&renderer=webgl"
flags = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--enable-webgl"]
with sync_playwright() as p:
    browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=flags)
    page = browser.new_page(viewport={"width": 1600, "height": 900})
    page.goto(url)
    time.sleep(5)  # the viewer loads before the run starts
    run = subprocess.Popen(
        ["kamlog", "run", "--object", "pitcher", "--iterations", "12000", "--burn-in", "2000", "--rng-seed", "4",
         "-q", "-o", f"{work}/pitcher.mcap", "--view", f"rerun+http://127.0.0.1:{grpc}/proxy"])
    time.sleep(15)
    page.screenshot(path="docs/views/live.png", timeout=180_000)  # a software renderer on a busy machine is slow
    run.wait()
    # A software-rendered viewer falls far behind a live run (about 50 s on a busy 2-core machine): a page
    # opened now reads what the server holds at once, up to the final status, instead of catching up.
    page.reload()
    time.sleep(30)
    page.screenshot(path="docs/views/live_end.png", timeout=180_000)
    browser.close()
print("wrote docs/views/live.png and docs/views/live_end.png")
EOF
