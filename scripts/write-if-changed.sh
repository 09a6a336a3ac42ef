#!/usr/bin/env bash
# write-if-changed.sh FILE TEXT: FILE holds TEXT afterwards; its mtime changes only when TEXT differs,
# so make rebuilds what depends on FILE exactly when TEXT (a seed, a config) changes.
set -euo pipefail
file=$1 text=$2
if [ -f "$file" ] && [ "$(cat "$file")" = "$text" ]; then exit 0; fi
mkdir -p "$(dirname "$file")"
printf '%s\n' "$text" > "$file"
