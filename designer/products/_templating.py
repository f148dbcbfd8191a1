"""Where the Jinja2 templates of the generated products live."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["load_template"]

_REPO_TEMPLATES = Path(__file__).resolve().parents[2] / "templates"


def load_template(name: str) -> str:
    """The text of template ``name``: package data ``designer.templates`` (installed), else
    the repository's ``templates/`` folder (a source checkout)."""
    try:
        resource = resources.files("designer.templates").joinpath(name)
        if resource.is_file():
            return resource.read_text(encoding="utf-8")
    except ModuleNotFoundError:
        pass
    return (_REPO_TEMPLATES / name).read_text(encoding="utf-8")
