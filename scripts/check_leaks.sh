#!/usr/bin/env bash
# OpenCL object leak check with PoCL's refcount tracing: runs a command (default: the core test
# suite) under POCL_DEBUG=refcount and reports every cl object (context, queue, program, kernel,
# buffer, event) that was retained or released but never freed. Exit 1 on a leak.
# Usage: scripts/check_leaks.sh [command ...]   (run from the repository root after building)
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -gt 0 ] || set -- build/tests/test_core
log=$(mktemp)
trap 'rm -f "$log"' EXIT
POCL_DEBUG=refcount "$@" > /dev/null 2> "$log" || { echo "check_leaks: '$*' failed"; exit 1; }
awk '
  /REFCOUNTS/ {
    sub(/.*REFCOUNTS \| /, "")
    verb = $1; $1 = ""; obj = $0
    sub(/\).*/, ")", obj); sub(/^ /, "", obj)
    if (verb == "Free") freed[obj] = 1; else seen[obj] = 1
  }
  END {
    n = 0; total = 0
    for (o in seen) { total++; if (!(o in freed)) { print "leak: " o; n++ } }
    printf "check_leaks: %d objects traced, %d not freed\n", total, n
    exit n > 0
  }' "$log"
