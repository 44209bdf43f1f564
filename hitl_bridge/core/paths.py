"""Where the shipped configuration lives, its default files, and how a user's path or short
name is resolved. Every default configuration path of the package is spelled here, once."""

from __future__ import annotations

from pathlib import Path

#: The repository root (the package is installed editable, as the README does).
REPO_ROOT = Path(__file__).resolve().parents[2]
#: The repository's configs/ folder.
CONFIG_DIR = REPO_ROOT / "configs"

# The defaults, relative to the repository root as a scenario file spells them (they are
# configuration values: a run's config/ copy and summary show them as written here).
DEFAULT_VEHICLE = "configs/vehicles/dual_system_hybrid.yaml"
DEFAULT_SIM = "configs/sim/default.yaml"
DEFAULT_AUTOPILOT = "configs/autopilot/default.yaml"
DEFAULT_OUTPUTS = "configs/outputs/standard_vtol.yaml"
DEFAULT_SCENARIO = "configs/scenarios/full_mission.yaml"


def resolve_config(path: str | Path) -> Path:
    """A path as given if it exists, else relative to the repository root (``configs/...``)."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    candidate = REPO_ROOT / p
    return candidate if candidate.exists() else p


def controller_config(name: str) -> Path:
    """``fxtdo-fxtismc`` -> configs/controllers/fxtdo_fxtismc.yaml; a path passes through."""
    if name.endswith((".yaml", ".yml")):
        return resolve_config(name)
    return CONFIG_DIR / "controllers" / f"{name.replace('-', '_')}.yaml"
