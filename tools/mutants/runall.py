#!/usr/bin/env python3
"""runall.py REPO MUTATIONS.json OUT.json [--only ids] [--text ids]
Runs every selector of every mutation against the schemata build (exes.txt from build.sh),
with SINFONIA_MUTANT=<id>; first the baseline (no mutant: every selector must pass).
Mutations named by --text are applied as text (old -> new), rebuilt (build.sh) and restored.
Records failing tests and the panic locations. Selectors whose test target does not exist in
REPO (tests/properties.rs before the change) are skipped and listed."""
import json, subprocess, sys, re, os, time
HERE = os.path.dirname(os.path.abspath(__file__))
repo, mp, op = sys.argv[1:4]
arg = lambda k: set(sys.argv[sys.argv.index(k)+1].split(',')) if k in sys.argv else None
only, text = arg('--only'), arg('--text') or set()
muts = json.load(open(mp))
res = json.load(open(op)) if os.path.exists(op) else {}
TESTS = sorted({s[1] for m in muts for s in m['tests'] if s[0] == '--test'})
def exes():
    e = {}
    for l in open(os.path.join(repo, 'exes.txt')):
        kind, name, path = l.split()
        e['--lib' if kind == 'lib' else name] = path
    return e
def run_sel(E, sel, mid):
    key = '--lib' if sel[0] == '--lib' else sel[1]
    filt = sel[1:] if sel[0] == '--lib' else sel[2:]
    if key not in E: return None
    env = dict(os.environ); env.pop('SINFONIA_MUTANT', None)
    if mid: env['SINFONIA_MUTANT'] = mid
    cmd = [E[key]] + filt + ['--test-threads', '2']
    t = time.time()
    try:
        p = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
        out, rc = p.stdout + p.stderr, p.returncode
    except subprocess.TimeoutExpired as ex:
        out, rc = (ex.stdout or b'').decode(errors='replace') if isinstance(ex.stdout, bytes) else (ex.stdout or ''), 124
    failed = re.findall(r'^test (\S+) \.\.\. FAILED', out, re.M)
    ran = re.findall(r'^test result: \S+\. (\d+) passed; (\d+) failed', out, re.M)
    n = sum(int(a) + int(b) for a, b in ran)
    locs = sorted(set(re.findall(r'panicked at ([^\s:]+:\d+)', out)))
    return dict(sel=' '.join(sel), rc=rc, failed=failed, at=locs, ran=n, secs=round(time.time()-t, 1),
                tail=out[-1500:] if rc != 0 else '')
def one(mid, m, E):
    fails, skipped, ran = [], [], 0
    for sel in m['tests']:
        r = run_sel(E, sel, mid)
        if r is None: skipped.append(' '.join(sel)); continue
        ran += r['ran']
        if r['rc'] != 0: fails.append(r)
    return fails, skipped, ran
E = exes()
if 'baseline' not in res:
    seen, base = set(), []
    for m in muts:
        for sel in m['tests']:
            if tuple(sel) in seen: continue
            seen.add(tuple(sel)); r = run_sel(E, sel, None)
            if r: base.append(r); print('baseline', r['sel'], r['rc'], r['ran'], r['secs'], flush=True)
    res['baseline'] = base
    json.dump(res, open(op, 'w'), indent=1)
    bad = [b for b in base if b['rc'] != 0]
    if bad: print('BASELINE FAILS', json.dumps(bad, indent=1)); sys.exit(1)
for m in sorted(muts, key=lambda m: m['id'] in text):  # text mutations last
    mid = m['id']
    if only and mid not in only: continue
    if mid in res and not only: continue
    t0 = time.time()
    if mid in text:
        path = os.path.join(repo, m['file']); src = open(path).read()
        if src.count(m['old']) != 1: res[mid] = {'status': 'bad-mutation'}; continue
        open(path, 'w').write(src.replace(m['old'], m['new'], 1))
        try:
            b = subprocess.run([os.path.join(HERE, 'build.sh'), repo] + TESTS, capture_output=True, text=True)
            E2 = exes()
            fails, skipped, ran = one(None, m, E2)
        finally:
            open(path, 'w').write(src)
            # back to the clean schemata build before anything else runs
            subprocess.run([os.path.join(HERE, 'build.sh'), repo] + TESTS, capture_output=True, text=True)
        mode = 'text'
    else:
        fails, skipped, ran = one(mid, m, E); mode = 'schema'
    status = 'killed' if fails else 'survived'
    res[mid] = dict(status=status, mode=mode, what=m['what'], file=m['file'], fails=fails, skipped=skipped, tests_run=ran, secs=round(time.time()-t0))
    print(mid, status, mode, [(f['sel'], f['failed'], f['at'], f['rc']) for f in fails], 'skipped', skipped, '%.0fs' % (time.time()-t0), flush=True)
    json.dump(res, open(op, 'w'), indent=1)
