#!/usr/bin/env bash
# Screenshot of the Rerun blueprint without a display: web viewer + headless chromium under Xvfb
# (the native viewer needs a GPU driver with R32Float, which llvmpipe lacks).
#   docs/telemetry/screenshot.sh RRD OUT.png [WAIT_S] [WIDTHxHEIGHT]
# Needs: chromium xvfb x11-apps imagemagick (apt). Everything binds 127.0.0.1.
set -euo pipefail
RRD=$(realpath "$1"); OUT=$2; WAIT=${3:-35}; SIZE=${4:-1920x1080}
W=${SIZE%x*}; H=${SIZE#*x}
PY=${PYTHON:-/work/main/.venv/bin/python}
RERUN=$("$PY" -c "from common.telemetry import rerun_binary; print(rerun_binary())")
port() { "$PY" -c "from common.telemetry import free_port; print(free_port())"; }
WEB=$(port); GRPC=$(port); DISP=:$((100 + RANDOM % 400))
export RERUN_ANALYTICS=0
TMP=$(mktemp -d)
HPID=
# the viewer loads the file over HTTP (much faster than streaming it through the gRPC proxy)
"$RERUN" --serve-web --bind 127.0.0.1 --web-viewer-port "$WEB" --port "$GRPC" >"$TMP/rerun.log" 2>&1 &
RPID=$!
FILEPORT=$(port)
cp "$RRD" "$TMP/recording.rrd"
"$PY" - "$TMP" "$FILEPORT" >"$TMP/http.log" 2>&1 <<'PYEOF' &
import functools, http.server, sys
class H(http.server.SimpleHTTPRequestHandler):
    def end_headers(self):
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()
http.server.ThreadingHTTPServer(("127.0.0.1", int(sys.argv[2])), functools.partial(H, directory=sys.argv[1])).serve_forever()
PYEOF
HPID=$!
Xvfb "$DISP" -screen 0 "${W}x${H}x24" -nolisten tcp >"$TMP/xvfb.log" 2>&1 &
XPID=$!
cleanup() { kill "$CPID" "$RPID" "$XPID" "$HPID" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$TMP"; }
CPID=
trap cleanup EXIT
sleep 3
DISPLAY=$DISP chromium --no-sandbox --no-first-run --disable-dev-shm-usage --disable-gpu-sandbox --use-gl=angle --use-angle=swiftshader \
  --enable-unsafe-swiftshader --user-data-dir="$TMP/chrome" --window-position=0,0 --window-size="$W,$H" \
  --kiosk "http://127.0.0.1:$WEB/?url=http%3A%2F%2F127.0.0.1%3A$FILEPORT%2Frecording.rrd" >"$TMP/chrome.log" 2>&1 &
CPID=$!
sleep "$WAIT"
kill -0 "$CPID" 2>/dev/null || { echo "chromium exited early:"; grep -v dbus "$TMP/chrome.log" | tail -5; exit 1; }
xwd -root -display "$DISP" | convert xwd:- "$OUT"
echo "wrote $OUT"
