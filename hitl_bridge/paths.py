"""Where the shipped configuration lives, and how a user's path or short name is resolved."""

from __future__ import annotations

from pathlib import Path

#: The repository's configs/ folder (the package is installed editable, as the README does).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def resolve_config(path: str | Path) -> Path:
    """A path as given if it exists, else relative to the repository root (``configs/...``)."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    candidate = CONFIG_DIR.parent / p
    return candidate if candidate.exists() else p


def controller_config(name: str) -> Path:
    """``fxtdo-fxtismc`` -> configs/controllers/fxtdo_fxtismc.yaml; a path passes through."""
    if name.endswith((".yaml", ".yml")):
        return resolve_config(name)
    return CONFIG_DIR / "controllers" / f"{name.replace('-', '_')}.yaml"
