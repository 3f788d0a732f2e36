"""Golden ticks of the whole-body controllers: replaying recorded observations, and
re-recording the outputs.

``tests/data/wbc_golden_ticks.npz`` holds runs recorded in closed loops: Krang 3-D and planar;
RES-CLF-QP, including relaxed ticks at tight limits; the weighted QP; eq. (17).  Per run it
keeps the observations (state, balance command, hand targets), the controller configuration and
the outputs for them.  ``test_controllers.test_ticks_reproduce_recorded_outputs`` replays the
observations through fresh controllers (:func:`replay`) and compares the outputs.

Re-recording keeps the observations and recomputes the outputs with the current controllers::

    .venv/bin/python tests/golden_ticks.py            # print the differences, write nothing
    .venv/bin/python tests/golden_ticks.py --write    # rewrite the outputs in the file

Use it only for an intended change of the controllers' numbers.  State the printed differences
to the previous recording in the commit message.
"""

from __future__ import annotations

import argparse
import ast
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from wip_msgs_py.paths import config_path
from wip_msgs_py.state import FullState
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import (
    BalanceReference,
    Observation,
    WbcOutput,
    WholeBodyController,
    make_controller,
)
from wip_wbc.model import FullBodyModel

GOLDEN = Path(__file__).parent / "data" / "wbc_golden_ticks.npz"
RUNS = ("krang_res", "krang_relax", "krang_w", "planar_res", "planar_pinv")
FIELDS = ("tau", "gamma", "q_ddot", "mu", "V", "margin")


def outputs(out: WbcOutput) -> dict[str, np.ndarray]:
    """The recorded fields of one output."""
    return {
        "tau": out.tau,
        "gamma": out.gamma,
        "q_ddot": out.q_ddot,
        "mu": out.mu,
        "V": np.array(list(out.clf_V.values())),
        "margin": np.array(list(out.clf_margin.values())),
    }


def controller(
    g: np.lib.npyio.NpzFile, run: str, backend: str = "reference"
) -> WholeBodyController:
    """A fresh controller configured as recorded for ``run``: the Python reference (whose
    numbers the recording holds), or with ``backend="compiled"`` the compiled tick."""
    robot, kind, overrides = g[f"{run}/meta"]
    base = WbcConfig.from_yaml(config_path("wbc.yaml"))
    params = {f: getattr(base, f) for f in base.__dataclass_fields__}
    params.update(ast.literal_eval(str(overrides)), controller=str(kind))
    return make_controller(FullBodyModel.load(str(robot)), WbcConfig(**params), backend=backend)


def observations(g: np.lib.npyio.NpzFile, run: str, planar: bool) -> Iterator[Observation]:
    """The recorded observations of ``run``, in order."""
    targets: dict[int, dict[str, np.ndarray]] = {}
    for k, ee, T in zip(
        g[f"{run}/target_tick"], g[f"{run}/target_ee"], g[f"{run}/target_pose"], strict=True
    ):
        targets.setdefault(int(k), {})[str(ee)] = T
    for k in range(g[f"{run}/q"].shape[0]):
        x, psi, x0, y0 = g[f"{run}/xyz"][k]
        state = FullState(x, psi, x0, y0, g[f"{run}/q"][k], g[f"{run}/nu"][k], planar)
        yield Observation(state, BalanceReference(*g[f"{run}/balance"][k]), targets.get(k, {}))


def replay(g: np.lib.npyio.NpzFile, run: str) -> Iterator[tuple[int, WbcOutput]]:
    """``(tick, output)`` of a fresh controller, configured as recorded, for every recorded
    observation of ``run``, in order."""
    c = controller(g, run)
    for k, obs in enumerate(observations(g, run, c.model.planar)):
        yield k, c.step(obs, c.config.control_period_s)


def relative_difference(value: np.ndarray, reference: np.ndarray) -> float:
    """``max |value - reference| / max(1, max |reference|)``."""
    return float(np.abs(value - reference).max() / max(1.0, np.abs(reference).max()))


def rerecord(g: np.lib.npyio.NpzFile) -> tuple[dict[str, np.ndarray], list[str]]:
    """Every array of ``g`` with the outputs recomputed, and one report line per run."""
    arrays = {key: g[key] for key in g.files}
    report = []
    for run in RUNS:
        fresh: dict[str, list[np.ndarray]] = {f: [] for f in (*FIELDS, "status")}
        worst = dict.fromkeys(FIELDS, 0.0)
        changed = []
        for k, out in replay(g, run):
            got = outputs(out)
            for f in FIELDS:
                fresh[f].append(got[f])
                worst[f] = max(worst[f], relative_difference(got[f], g[f"{run}/{f}"][k]))
            fresh["status"].append(np.array(out.status.value))
            if out.status.value != g[f"{run}/status"][k]:
                changed.append(f"{k}: {g[f'{run}/status'][k]} -> {out.status.value}")
        for f, values in fresh.items():
            arrays[f"{run}/{f}"] = np.array(values).astype(g[f"{run}/{f}"].dtype)
        text = ", ".join(f"{f} {worst[f]:.2e}" for f in FIELDS)
        report.append(f"{run}: worst relative differences {text}; status changes: {changed}")
    return arrays, report


def main(argv: list[str] | None = None) -> None:
    """Print the differences of a re-recording; ``--write`` rewrites the file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"rewrite {GOLDEN.name}")
    args = parser.parse_args(argv)
    with np.load(GOLDEN) as g:
        arrays, report = rerecord(g)
    print("\n".join(report))
    if args.write:
        np.savez_compressed(GOLDEN, **arrays)
        print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
