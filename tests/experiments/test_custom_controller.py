"""A fourth controller is one class and one YAML file: the README's example, taken from the
README itself (its "Add your own attitude controller" section) and flown here."""

from __future__ import annotations

import re
import sys
import types
from pathlib import Path

import numpy as np

from hitl_bridge.core.paths import REPO_ROOT
from hitl_bridge.experiments import metrics
from hitl_bridge.experiments.runner import build, run_direct
from hitl_bridge.experiments.scenario import load_scenario


def _readme_example() -> tuple[str, str]:
    """The section's Python and YAML code blocks, verbatim."""
    text = (REPO_ROOT / "README.md").read_text()
    section = text.split("## Add your own attitude controller", 1)[1].split("\n## ", 1)[0]
    python = re.search(r"```python\n(.*?)```", section, re.S)
    yaml = re.search(r"```yaml\n(.*?)```", section, re.S)
    assert python is not None and yaml is not None, "the README's example has moved"
    return python.group(1), yaml.group(1)


def test_the_readme_controller_flies_the_rw_step(tmp_path: Path) -> None:
    code, yaml_text = _readme_example()
    module = types.ModuleType("readme_pd_example")
    sys.modules[module.__name__] = module  # dataclasses look the module up by name
    exec(compile(code, "README.md", "exec"), module.__dict__)  # registers "pd-example"
    yaml_file = tmp_path / "my_pd.yaml"
    yaml_file.write_text(yaml_text)
    sc = load_scenario("configs/scenarios/step_rw_clean.yaml", controller=str(yaml_file))
    run = build(sc)
    assert type(run.autopilot.attitude).__name__ == "PdExample"
    log = run_direct(run)
    for ax in ("roll", "pitch", "yaw"):
        y, ref = log.column(f"{ax}_deg"), log.column(f"{ax}_ref_deg")
        rmse = metrics.rmse(y - ref)
        print(f"pd-example {ax}: RMSE {rmse:.3f} deg")
        # a critically damped 10 rad/s PD without integral action: it follows the 3 deg step
        # but keeps an offset against the hover drift's aerodynamic moments (~1 deg)
        assert np.all(np.isfinite(y))
        assert rmse < 1.0
        assert abs(y[-1] - ref[-1]) < 1.5
