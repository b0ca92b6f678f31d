#!/bin/bash
# build.sh REPO TESTS... : one mutants-profile build of the lib tests and the named test targets
cd "$1"; shift
args=(--lib); for t in "$@"; do [ -f tests/$t.rs ] && args+=(--test $t); done
cargo test --profile mutants --no-run "${args[@]}" --message-format=json 2>build.err | python3 -c '
import sys,json
for l in sys.stdin:
    try: m=json.loads(l)
    except: continue
    if m.get("reason")=="compiler-artifact" and m.get("executable") and m["profile"]["test"]:
        print(m["target"]["kind"][0], m["target"]["name"], m["executable"])
' > exes.txt
echo rc=$? ; cat exes.txt
