#!/usr/bin/env bash
# Make sure Debian's headless-capable `chromium` is at /usr/bin/chromium (used by the
# leaderboard browser test, tests/test_leaderboard.py). Idempotent:
#   exit 0  chromium present (already, or installed now)
#   exit 1  not present and could not be installed (prints why)
# Installing needs root (apt-get); nothing is done if chromium is already there.
set -u
CHROMIUM=/usr/bin/chromium

if [ -x "$CHROMIUM" ]; then
    echo "ensure_chromium: $CHROMIUM present ($("$CHROMIUM" --version 2>/dev/null || echo 'version unknown'))"
    exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
    echo "ensure_chromium: $CHROMIUM missing and not running as root; cannot apt-get install chromium" >&2
    exit 1
fi

if ! command -v apt-get >/dev/null 2>&1; then
    echo "ensure_chromium: $CHROMIUM missing and apt-get not available (not a Debian/Ubuntu system)" >&2
    exit 1
fi

echo "ensure_chromium: $CHROMIUM missing; running: apt-get update -qq"
if ! apt-get update -qq; then
    echo "ensure_chromium: apt-get update failed" >&2
    exit 1
fi
echo "ensure_chromium: running: DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium"
if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; then
    echo "ensure_chromium: apt-get install chromium failed" >&2
    exit 1
fi

if [ -x "$CHROMIUM" ]; then
    echo "ensure_chromium: installed $("$CHROMIUM" --version 2>/dev/null || echo "$CHROMIUM")"
    exit 0
fi
echo "ensure_chromium: apt-get finished but $CHROMIUM is still missing" >&2
exit 1
