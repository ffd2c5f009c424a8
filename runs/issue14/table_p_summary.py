"""The Table P points that carry issue 14's targets, one row per method, from a merged table_p.md (recipes/table.py
--table-p): success at the default, min gap at d* 0.2 / 0.6, speed / v_pref at each speed fraction, side shares at d* 0.4.

    python runs/issue14/table_p_summary.py runs/issue14/table_p_select/table_p.md
"""
import sys
rows = {}
for line in open(sys.argv[1]):
    c = [x.strip() for x in line.strip().strip("|").split("|")]
    if len(c) < 10 or c[0] in ("Method", "---") or c[0].startswith("-"): continue
    rows[(c[0], c[1], c[2], c[3])] = c
order = []
for k in rows:
    if k[0] not in order: order.append(k[0])
print("| method | SR % (0.25 m, no side, full speed) | min gap at d* 0.2 / 0.6 m | speed / v_pref at f* 0.6 / 0.8 / 1.0 | on side -1 / +1 % (d* 0.4) |")
print("|---|---|---|---|---|")
g = lambda m, d, s, f, i: rows[(m, d, s, f)][i].split(" [")[0]
for m in order:
    print(f"| {m} | {rows[(m,'0.25','0','1')][4]} | {g(m,'0.2','0','1',5)} / {g(m,'0.6','0','1',5)} | {g(m,'0.25','0','0.6',7)} / {g(m,'0.25','0','0.8',7)} / {g(m,'0.25','0','1',7)} | {g(m,'0.4','-1','1',9)} / {g(m,'0.4','+1','1',9)} |")
