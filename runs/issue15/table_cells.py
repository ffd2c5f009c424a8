"""Cells of issue 15's record tables (accept_table.py, scope4_table.py, ppo_table.py): a metric with its 95 %
interval from a metrics.json setting, and whether two settings' intervals are apart."""


def cell(d: dict, k: str) -> str:
    """``value [lo, hi]`` of metric ``k`` in setting ``d``; "n/a" when it is missing."""
    v, ci = d.get(k), d.get(k + "_ci") or [None, None]
    return "n/a" if v is None else f"{v:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


def mark(a: dict, b: dict, k: str, sign: str) -> str:
    """'better' / 'worse' (``sign`` "+": higher is better, "-": lower) when the 95 % intervals of ``a`` and
    ``b`` do not overlap, '~' when they do, '' when one is missing."""
    ca, cb = a.get(k + "_ci"), b.get(k + "_ci")
    if not ca or not cb or None in ca or None in cb:
        return ""
    if ca[0] > cb[1]:
        return "better" if sign == "+" else "worse"
    if ca[1] < cb[0]:
        return "worse" if sign == "+" else "better"
    return "~"


def arm_rows(arms: list, metrics: list, seeds: list, compare: bool, extra=None):
    """Table rows ``| seed | arm | tested | SR 5 / 10 / 15 | metric cells |`` per seed and arm: ``arms`` are
    (name, run folder, drawn-preference folder) with ``{s}`` for the seed, ``metrics`` (key, sign) pairs read at
    10 humans from the drawn-preference metrics.json; an arm without a finished run is left out. ``compare``:
    each cell after the first arm's row carries `mark` against that first arm. ``extra(run folder)``: more cells
    appended to each row (a list of strings)."""
    import json
    from pathlib import Path

    def load(path: Path) -> dict | None:
        f = path / "metrics.json"
        return json.loads(f.read_text()) if f.exists() else None

    for s in seeds:
        base = None
        for name, run, pref in arms:
            test, drawn = load(Path(str(run).format(s=s))), load(Path(str(pref).format(s=s)))
            if test is None:
                continue
            p = drawn["settings"]["10"] if drawn else {}
            base = p if base is None else base
            marks = [mark(p, base, k, sign) if compare and p is not base else "" for k, sign in metrics]
            sr = " / ".join(f"{100 * test['settings'][h]['success_rate']:.1f}" for h in ("5", "10", "15"))
            more = [] if extra is None else extra(Path(str(run).format(s=s)))
            yield (f"| {s} | {name} | {test.get('tested')} | {sr} | "
                   + " | ".join([f"{cell(p, k)} {m}".strip() for (k, _), m in zip(metrics, marks)] + more) + " |")


def split_tag(args: list) -> tuple:
    """``--tag TAG`` out of a recipe's arguments: (TAG or "", the other arguments in order)."""
    if "--tag" not in args:
        return "", list(args)
    i = args.index("--tag")
    return args[i + 1], args[:i] + args[i + 2:]
