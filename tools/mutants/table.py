#!/usr/bin/env python3
"""table.py MUTATIONS.json BEFORE.json AFTER.json: the kill table (markdown) of two runall.py runs."""
import json, sys
M = json.load(open(sys.argv[1])); B = json.load(open(sys.argv[2])); A = json.load(open(sys.argv[3]))
def cell(r):
    if r is None: return '-'
    if r['status'] != 'killed': return 'S'
    f = r['fails'][0]
    t = f['failed'][0].split('::')[-1] if f['failed'] else '(rc %d)' % f['rc']
    return 'K `%s` (%s)' % (t, ', '.join(f['at'][:2]))
kb = ka = 0
print('| id | file | mutation | before | after |\n|---|---|---|---|---|')
for m in M:
    b, a = B.get(m['id']), A.get(m['id'])
    kb += bool(b) and b['status'] == 'killed'; ka += bool(a) and a['status'] == 'killed'
    print('| %s | %s | %s | %s | %s |' % (m['id'], m['file'].replace('src/inference/', ''), m['what'], cell(b), cell(a)))
print('\nbefore %d/%d killed, after %d/%d' % (kb, len(M), ka, len(M)))
