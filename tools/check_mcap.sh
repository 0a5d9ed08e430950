#!/usr/bin/env bash
# Reads an MCAP file with an independent reader (the Python `mcap` package, through the peer script
# mcap_check.py), prints what it found, and checks that each expected topic is there with at least
# one message.
#
# Usage: tools/check_mcap.sh FILE.mcap [TOPIC ...]
#   TOPIC ...    the topics to expect (default: the view's: /pose /tf /path /gnss /gnss/status /scan
#                /route /nav /log)
#   PEERS_VENV   the peers' virtualenv (its bin/python has `mcap`); default: python3
#   PEER_SCRIPT  path of mcap_check.py (default: ../shared/peers/mcap_check.py beside the checkout)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
[ $# -ge 1 ] || { sed -n '2,12p' "$0" >&2; exit 2; }
file="$1"; shift
if [ $# -gt 0 ]; then topics=("$@"); else topics=(/pose /tf /path /gnss /gnss/status /scan /route /nav /log); fi
py="python3"
[ -n "${PEERS_VENV:-}" ] && py="$PEERS_VENV/bin/python"
script="${PEER_SCRIPT:-$here/../shared/peers/mcap_check.py}"
"$py" "$script" "$file"
json="$("$py" "$script" "$file" --json)"
"$py" - "$json" "${topics[@]}" <<'PY'
import json, sys
found = json.loads(sys.argv[1])["topics"]
missing = [t for t in sys.argv[2:] if found.get(t, {}).get("messages", 0) == 0]
if missing:
    print("missing or empty: " + " ".join(missing), file=sys.stderr)
    sys.exit(1)
print(f"ok: {len(sys.argv) - 2} topics, each with messages")
PY
