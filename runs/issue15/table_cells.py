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
