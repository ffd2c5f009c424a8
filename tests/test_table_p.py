"""Table P (navidiff.eval.preferences): the grid, fixed preferences on the same scenes, seed merging, the recipes."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from tensordict.nn import TensorDictModule, TensorDictModuleBase

from conftest import REPO_ROOT
from navidiff import keys
from navidiff.envs import make_env_config
from navidiff.envs.factory import to_env_config
from navidiff.eval.preferences import evaluate_preferences, grid_points, table_p_markdown
from navidiff.policies import make_policy

OVERRIDES = ["env=tiny", "env.num_humans=3", "eval.episodes=10", "eval.bootstrap=50", "eval.preference_grid.humans=[3]",
             "eval.render_episodes=[]"]


def test_grid_points_default_grid_and_errors() -> None:
    cfg = make_env_config([])
    pts = grid_points(cfg.eval.preference_grid)
    # 3 distances x 3 sides at full speed, then 3 speeds at 0.25 m, side 0
    assert len(pts) == 12 and len({p["name"] for p in pts}) == 12
    assert [(p["social_distance"], p["passing_side"], p["speed_fraction"]) for p in pts[-3:]] == [
        (0.25, 0, 0.6), (0.25, 0, 0.8), (0.25, 0, 1.0)]
    assert pts[0]["name"] == "d0.2_s-1_f1" and pts[1]["name"] == "d0.2_s0_f1"
    dup = grid_points({"social_distance": [0.25], "sides": [0], "speed_fraction": [1.0], "default_distance": 0.25})
    assert len(dup) == 1  # the speed point equal to a distance point is not repeated
    for field, value, match in (("sides", [2], "-1 .left., 0 .none. or 1"), ("speed_fraction", [1.5], r"\(0, 1\]"),
                                ("social_distance", [-0.1], r"\[0, 3\] m"), ("social_distance", [], "non-empty")):
        bad = {"social_distance": [0.2], "sides": [0], "speed_fraction": [1.0], "default_distance": 0.25, field: value}
        with pytest.raises(ValueError, match=f"eval.preference_grid.{field}=.*{match}"):
            grid_points(bad)


class _Recorder(TensorDictModuleBase):
    """The linear policy (which ignores the preference), keeping every preference it was shown."""

    def __init__(self, inner: TensorDictModule) -> None:
        super().__init__()
        self.inner, self.seen = inner, []
        self.in_keys, self.out_keys = [*inner.in_keys, keys.PREFERENCE], list(inner.out_keys)

    def forward(self, td):
        self.seen.append(td.get(keys.PREFERENCE).clone())
        return self.inner(td)


def test_fixed_preferences_on_the_same_scenes(tmp_path) -> None:
    cfg = make_env_config([*OVERRIDES, "eval.preference_grid.social_distance=[0.2,0.6]",
                           "eval.preference_grid.sides=[-1,1]", "eval.preference_grid.speed_fraction=[0.6]"])
    linear = make_policy(make_env_config(["policy=linear"]).policy, to_env_config(cfg.env))
    rec = _Recorder(linear)
    result = evaluate_preferences(rec, cfg, tmp_path, "linear")
    pts = result["points"]
    assert [p["name"] for p in pts] == ["d0.2_s-1_f1", "d0.2_s+1_f1", "d0.6_s-1_f1", "d0.6_s+1_f1", "d0.25_s0_f0.6"]
    # every episode of a point saw exactly the point's preference
    firsts = {tuple(round(v, 6) for v in s[0].tolist()) for s in rec.seen}  # float32 env
    assert firsts == {(p["social_distance"], float(p["passing_side"]), p["speed_fraction"]) for p in pts}
    for s in rec.seen:
        assert bool((s == s[0]).all())  # one preference for the whole batch
    # a policy that ignores the preference does the same on every point: same scenes, same motion
    s3 = [p["settings"]["3"] for p in pts]
    for key in ("success_rate", "min_human_gap", "path_length", "passes"):
        assert len({json.dumps(s[key]) for s in s3}) == 1, key
    # ... while the compliance targets move: a larger preferred distance is met on fewer steps
    assert s3[2]["distance_compliance"] < s3[0]["distance_compliance"]
    # sides -1 and +1 split the same passes (none exactly on the heading line)
    assert s3[0]["passes"] > 0  # the scenes do have passes
    assert s3[0]["side_compliance_pooled"] + s3[1]["side_compliance_pooled"] == pytest.approx(1.0)
    saved = json.loads((tmp_path / "preferences.json").read_text())
    assert saved["points"][0]["settings"]["3"]["episodes"] == 10 and saved["humans"] == [3]
    assert "| linear | 0.6 | +1 | 1 |" in (tmp_path / "table_p.md").read_text()


def test_table_p_merges_seeds_with_a_student_t_interval() -> None:
    def run(seed, sr):
        return {"policy": "m", "humans": [10], "episodes_per_point": 500, "config": {"seed": seed},
                "points": [{"name": "d0.2_s0_f1", "social_distance": 0.2, "passing_side": 0, "speed_fraction": 1.0,
                            "settings": {"10": {"success_rate": sr, "success_rate_ci": [0, 1]}}}]}
    one = table_p_markdown([run(0, 0.8)])
    assert "| m | 0.2 | 0 | 1 | 80.0 [0.0, 100.0] |" in one and "intervals over episodes" in one
    three = table_p_markdown([run(0, 0.8), run(1, 0.9), run(2, 1.0)])
    half = 4.303 * 0.1 / 3 ** 0.5  # t_{0.975, 2} * sd / sqrt(3), clipped at 100 %
    assert f"| m | 0.2 | 0 | 1 | 90.0 [{100 * (0.9 - half):.1f}, 100.0] |" in three and "mean over seeds" in three
    orca = {**run(0, 0.5), "policy": "orca"}
    mixed = table_p_markdown([run(0, 0.8), run(1, 0.9), run(2, 1.0), orca])
    assert ("m (3 seeds): mean over seeds with a 95 % Student-t interval across seeds; the other rows (one run): "
            "95 % intervals over episodes") in mixed
    with pytest.raises(ValueError, match="no preferences.json"):
        table_p_markdown([])


def test_evaluate_recipe_grid_and_table_p(tmp_path) -> None:
    env = {"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"}
    runs = []
    for name in ("linear", "orca"):
        run = tmp_path / name / ("pretrain" if name == "linear" else "")  # a pipeline's PPO stage: its own row
        out = subprocess.run([sys.executable, "recipes/evaluate.py", *OVERRIDES, "eval.humans=[3]", f"policy={name}",
                              "eval.preferences=grid", f"hydra.run.dir={run}"], cwd=REPO_ROOT, capture_output=True,
                             text=True, timeout=300, env=env)
        assert out.returncode == 0, out.stderr[-3000:]
        assert str(run / "preferences.json") in out.stdout and f"| {name} | 0.6 | -1 | 1 |" in out.stdout
        runs.append(str(run))
    out = subprocess.run([sys.executable, "recipes/table.py", *runs, "--table-p", str(tmp_path / "p.md"),
                          "--figure-p", str(tmp_path / "p.png")], cwd=REPO_ROOT, capture_output=True, text=True,
                         timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    text = (tmp_path / "p.md").read_text()
    assert text.count("| linear (pre-training) |") == 12 and text.count("| orca |") == 12
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    bad = subprocess.run([sys.executable, "recipes/evaluate.py", *OVERRIDES, "policy=linear", "eval.preferences=grd",
                          f"hydra.run.dir={tmp_path / 'bad'}"], cwd=REPO_ROOT, capture_output=True, text=True,
                         timeout=120, env=env)
    assert bad.returncode != 0 and "eval.preferences='grd': allowed: default, grid" in bad.stderr
    assert not (tmp_path / "bad" / "metrics.json").exists()


def test_table_i_tests_every_row_at_the_same_preference(tmp_path) -> None:
    """eval.test_preference: a policy trained (configured) with random preferences is tested at the default one,
    on the same scenes as every other row; null keeps the env's draw; a bad value names the field."""
    import csv

    from navidiff.eval.evaluate import evaluate, with_preference
    from navidiff.eval.report import table_markdown

    base = ["env=tiny", "env.num_humans=3", "eval.episodes=8", "eval.humans=[3]", "eval.bootstrap=20",
            "eval.render_episodes=[]"]
    drawn = ["env.preference.social_distance_range=[0.2,0.6]", "env.preference.sides=[-1,0,1]",
             "env.preference.speed_fraction_range=[0.6,1.0]"]
    plain, random = make_env_config(base), make_env_config([*base, *drawn])
    policy = make_policy(make_env_config(["policy=linear"]).policy, to_env_config(plain.env))
    out = {}
    for name, cfg in (("plain", plain), ("random", random), ("drawn", make_env_config([*base, *drawn,
                                                                                         "eval.test_preference=null"]))):
        res = evaluate(policy, cfg, tmp_path / name, policy_name=name, progress=False)
        rows = list(csv.DictReader((tmp_path / name / "episodes.csv").open()))
        out[name] = (res, {(r["pref_social_distance"], r["pref_side"], r["pref_speed_fraction"]) for r in rows})
    assert out["random"][0]["test_preference"] == [0.25, 0.0, 1.0] and out["drawn"][0]["test_preference"] is None
    assert out["random"][1] == {("0.25", "0", "1.0")} == out["plain"][1]
    assert len(out["drawn"][1]) == 8  # each episode its own draw
    for key in ("success_rate", "path_length", "min_human_gap", "passes"):  # the same scenes and motion
        assert out["random"][0]["settings"]["3"][key] == out["plain"][0]["settings"]["3"][key], key
    text = table_markdown([out["plain"][0], out["random"][0]])
    assert "Every row tested at the same preference: social distance 0.25 m, passing side 0 (none), speed fraction 1" in text
    assert "different preferences" in table_markdown([out["plain"][0], out["drawn"][0]])
    for bad, match in (([0.25, 0], "expected"), ([5.0, 0, 1.0], r"\[0, 3\] m"), ([0.25, 2, 1.0], "passing_side 2"),
                       ([0.25, 0, 0.0], r"\(0, 1\]")):
        with pytest.raises(ValueError, match=f"eval.test_preference.*{match}|{match}"):
            with_preference(plain, bad)
