"""Sphinx configuration of the documentation site.

Build it (with the ``docs`` extra installed) from the repository root with::

    sphinx-build -W --keep-going -n -b html docs docs/_build/html

The guide pages are the Markdown files of ``docs/`` (myst-parser), the notebooks of
``notebooks/`` are copied into ``docs/_notebooks/`` and executed in quick mode
(``DESIGNER_NOTEBOOK_QUICK=1``) by myst-nb, and ``docs/api/`` is the API reference
(autodoc + napoleon).  MathJax 3 comes with the ``sphinx-mathjax-offline`` package of the
``docs`` extra and is copied into the site's ``_static/mathjax/``: the pages render their
formulas without a network (``sphinx.ext.mathjax`` alone would load MathJax from a CDN).
"""

from __future__ import annotations

import dataclasses
import filecmp
import functools
import importlib
import inspect
import os
import re
import shutil
import sys
from pathlib import Path

from sphinx.util import logging as _sphinx_logging

_LOGGER = _sphinx_logging.getLogger("designer.docs")

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent

# -- project ---------------------------------------------------------------------------------
project = "designer"
author = "the designer developers"
copyright = "the designer developers, MIT License"
from designer import __version__ as release  # the package must be installed (pip install ".[docs]")

version = release

extensions = [
    "myst_nb",  # Markdown pages (myst-parser) and executed notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    # MathJax from the pip package (docs extra), copied into _static/mathjax and loaded from there:
    # the site renders its formulas offline, without the CDN sphinx.ext.mathjax loads by default
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "Thumbs.db",
    ".DS_Store",
    "**.ipynb_checkpoints",
]
templates_path: list[str] = []
html_static_path = ["_static"] if (DOCS / "_static").is_dir() else []

# -- the notebooks: copied in from notebooks/ and executed in quick mode ---------------------
NOTEBOOK_SOURCE = ROOT / "notebooks"
NOTEBOOK_COPY = DOCS / "_notebooks"  # generated at every build, ignored by git


def _copy_notebooks() -> None:
    """Mirror ``notebooks/*.ipynb`` into ``docs/_notebooks/``.

    Sphinx reads no sources outside its source folder; a copy (rather than symlinks) works
    everywhere.  Unchanged notebooks are not rewritten, so an incremental build does not
    execute them again; notebooks that were removed from ``notebooks/`` are removed here.
    """
    NOTEBOOK_COPY.mkdir(exist_ok=True)
    wanted = {p.name: p for p in sorted(NOTEBOOK_SOURCE.glob("*.ipynb"))}
    for stale in NOTEBOOK_COPY.glob("*.ipynb"):
        if stale.name not in wanted:
            stale.unlink()
    for name, source in wanted.items():
        target = NOTEBOOK_COPY / name
        if not target.exists() or not filecmp.cmp(source, target, shallow=False):
            shutil.copyfile(source, target)


_copy_notebooks()

# The notebooks' own switch: short horizons and closed loops (docs/notebooks.md).  The kernel
# inherits this process's environment; DESIGNER_NOTEBOOK_QUICK=0 sphinx-build ... builds the
# site with the paper's full runs (long).
os.environ.setdefault("DESIGNER_NOTEBOOK_QUICK", "1")
# The kernel draws inline only with its own backend; a non-interactive MPLBACKEND (Agg, as the
# tests set) would leave the pages without figures.
os.environ.pop("MPLBACKEND", None)

# "force": every notebook whose page is (re)read is executed, so the site always shows what
# the current code produces (an incremental build re-executes only changed notebooks).
# DESIGNER_DOCS_EXECUTE=cache keeps outputs in docs/_build/.jupyter_cache between clean
# builds; =off renders the notebooks without outputs (fast, for work on the prose).
nb_execution_mode = os.environ.get("DESIGNER_DOCS_EXECUTE", "force")
nb_execution_cache_path = str(DOCS / "_build" / ".jupyter_cache")
nb_execution_timeout = 300  # seconds per cell (the longest quick-mode cell, the boat's run: ~90 s)
nb_execution_raise_on_error = True  # a cell that raises fails the build
nb_execution_show_tb = True  # ... and its traceback is printed in the log
nb_execution_in_temp = True  # notebook 04 exports files: into a temporary folder, not docs/
nb_kernel_rgx_aliases = {".*": "python3"}  # the kernel of the Python running Sphinx
nb_merge_streams = True

# -- MyST ------------------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
# The guide pages link to each other's sections with GitHub's anchors (cli.md#designer-models).
myst_heading_anchors = 4

# -- the API reference -----------------------------------------------------------------------
autodoc_member_order = "bysource"
autodoc_default_options = {
    "members": True,
    "undoc-members": True,  # methods and properties without a docstring; not dataclass fields (below)
}
# (api/errors.rst shows the bases: the exception hierarchy)
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
autoclass_content = "class"

# External projects' inventories (intersphinx) cannot be fetched while building offline; their
# types stay plain text rather than links.
nitpick_ignore_regex = [
    ("py:.*", r"(numpy|sympy|casadi|matplotlib|ipywidgets|distributed|dask|pathlib|os|flint|tqdm)(\..*)?"),
    ("py:class", r"Path|Figure|np\.ndarray|sp\.\w+"),
    # Private modules (a name with a leading underscore) are not part of the reference; the
    # few of their objects that users meet are documented where they are met (api/*.rst) and
    # reached through _public_target below.  Other references to them stay plain text.
    ("py:.*", r"(designer(\.\w+)*\.)?_\w+(\.\w+)*"),
]
nitpick_ignore: list[tuple[str, str]] = []

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = False  # Attributes become attribute entries that :attr: links can reach
napoleon_use_rtype = False
napoleon_attr_annotations = True  # an Attributes entry shows the field's annotation


_SECTION = re.compile(
    r"^(?P<indent>\s*)(?P<title>Parameters|Other Parameters|Attributes|Keyword Arguments|Raises|Warns|Returns|Yields)\s*$"
)
_ENTRY = re.compile(r"^(?P<names>[*\w.]+(?:\s*,\s*[*\w.]+)*):[ \t]+(?P<text>\S.*)$")
# the first line of an entry of Parameters or Attributes: ``name``, ``a, b: text``, ``name : type``
_FIELD = re.compile(r"^[*\w.]+(?:\s*,\s*[*\w.]+)*\s*(?::.*)?$")
# what numpydoc allows as the first line of a Returns entry: ``type``, ``name : type``, ``a, b``
_RETURN_TYPE = re.compile(r"^(?:\S+|\S+ : .*|[\w.]+(?:\s*,\s*[\w.]+)+)$")


def _is_underline(line: str) -> bool:
    return bool(line.strip()) and set(line.strip()) == {"-"}


def _entries_one_per_line(app, what, name, obj, options, lines: list[str]) -> None:
    """Adapt the package's two liberties with numpydoc before napoleon reads the docstring.

    * Parameters and Attributes entries are written ``name: what it is`` on one line;
      numpydoc (and napoleon) would read the text after the colon as the entry's *type*.
      The text moves onto its own, indented line.
    * Some Returns sections are a sentence rather than ``type`` + indented description;
      napoleon would read every unindented line as a type.  Such a section becomes a
      ``:returns:`` field holding the sentence.
    """
    out: list[str] = []
    i = 0
    while i < len(lines):
        header = _SECTION.match(lines[i])
        if not (header and i + 1 < len(lines) and _is_underline(lines[i + 1])):
            out.append(lines[i])
            i += 1
            continue
        indent, title = header.group("indent"), header.group("title")
        # the section's body: up to the next section header or a line indented less
        j = i + 2
        prose_follows = False
        while j < len(lines):
            line = lines[j]
            if line.strip() and not line.startswith(indent):
                break
            if line.strip() and j + 1 < len(lines) and _is_underline(lines[j + 1]):
                break
            if (
                title not in ("Returns", "Yields")
                and line.strip()
                and not lines[j - 1].strip()
                and line.startswith(indent)
                and not line[len(indent) :].startswith((" ", "\t"))
                and not _FIELD.match(line[len(indent) :])
            ):
                prose_follows = True  # a paragraph after the entries: not an entry
                break
            j += 1
        body = lines[i + 2 : j]
        first = next((line for line in body if line.strip()), "")
        if title in ("Returns", "Yields") and first.startswith(indent) and not first[len(indent) :].startswith(
            (" ", "\t")
        ):
            if not _RETURN_TYPE.match(first.strip()):
                text = [line[len(indent) :] if line.startswith(indent) else line.strip() for line in body]
                while text and not text[-1].strip():
                    text.pop()
                field = ":returns:" if title == "Returns" else ":Yields:"
                while out and not out[-1].strip():
                    out.pop()
                out += ["", ""]  # two blank lines end the section before for napoleon
                out.append(f"{indent}{field} {text[0]}")
                out += [f"{indent}    {line}" if line.strip() else "" for line in text[1:]]
                out.append("")
                i = j
                continue
        out += lines[i : i + 2]
        for line in body:
            entry = None
            if title not in ("Returns", "Yields") and line.startswith(indent):
                entry = _ENTRY.match(line[len(indent) :])
            if entry:
                out.append(indent + entry.group("names"))
                out.append(indent + "    " + entry.group("text"))
            else:
                out.append(line)
        if prose_follows:
            out.append("")  # two blank lines end a section for napoleon
        i = j
    lines[:] = out


# Napoleon reads the first line of an attribute's or property's docstring as ``type: text``
# when it holds a colon; the package writes sentences there ("The system the MPC controls: the
# extension (5), ...").  Such docstrings are kept as written.
_INLINE_TYPE = re.compile(r"^[\w.\[\]]+(?:\s*(?:\||,| or )\s*[\w.\[\]]+)*$")
_KEEP: dict[tuple[str, str], list[str]] = {}


def _keep_attribute_sentences(app, what, name, obj, options, lines: list[str]) -> None:
    if what in ("attribute", "property", "data") and lines and ":" in lines[0]:
        before = re.split(r"(?<!:):(?!:)", re.sub(r"(:\w+:)?`[^`]*`", "", lines[0]), maxsplit=1)[0]
        if before != lines[0] and not _INLINE_TYPE.match(before.strip()):
            _KEEP[(what, name)] = list(lines)


def _restore_attribute_sentences(app, what, name, obj, options, lines: list[str]) -> None:
    kept = _KEEP.pop((what, name), None)
    if kept is not None:
        lines[:] = kept


_ATTRIBUTE_NAMES = re.compile(r"^([*\w]+(?:\s*,\s*[*\w]+)*)\s*(?::.*)?$")


@functools.lru_cache(maxsize=None)
def _attributes_section_names(cls: type) -> frozenset[str]:
    """The names that the Attributes section of a class's own docstring describes."""
    names: set[str] = set()
    doc_lines = (inspect.cleandoc(cls.__doc__) if isinstance(cls.__dict__.get("__doc__"), str) else "").splitlines()
    in_section = False
    for k, line in enumerate(doc_lines):
        if k + 1 < len(doc_lines) and _is_underline(doc_lines[k + 1]):
            in_section = line.strip() == "Attributes"
            continue
        if in_section and line.strip() and not _is_underline(line) and not line.startswith((" ", "\t")):
            entry = _ATTRIBUTE_NAMES.match(line)
            if entry:
                names.update(n.strip() for n in entry.group(1).split(","))
    return frozenset(names)


def _class_being_documented() -> type | None:
    """The class whose members autodoc is filtering (``autodoc-skip-member`` does not say)."""
    frame = sys._getframe(2)
    while frame is not None:
        props = frame.f_locals.get("props")  # Sphinx >= 9: sphinx.ext.autodoc._dynamic._member_finder
        if props is not None and inspect.isclass(getattr(props, "_obj", None)):
            return props._obj
        documenter = frame.f_locals.get("self")  # Sphinx < 9: the ClassDocumenter
        if documenter is not None and inspect.isclass(getattr(documenter, "object", None)):
            return documenter.object
        frame = frame.f_back
    return None


def _skip_fields_documented_above(app, what, name, obj, skip, options):
    """A field that its class's Attributes section describes is not listed a second time.

    Napoleon turns the Attributes section into attribute entries; ``undoc-members`` would
    add the same dataclass fields again (Sphinx: "duplicate object description").  Fields the
    section does not name, methods and properties are still listed.
    """
    if skip or what not in ("class", "exception"):
        return None
    if inspect.isroutine(obj) or isinstance(obj, (property, functools.cached_property)):
        return None
    cls = _class_being_documented()
    if cls is not None and name in _attributes_section_names(cls):
        return True
    return None


_FACTORY_DEFAULT = re.compile(r"\b(?P<name>\w+)(?P<annotation>: [^=]*?)?= <factory>")


def _factory_defaults(app, what, name, obj, options, signature, return_annotation):
    """A dataclass field with a ``default_factory`` shows ``= <factory>`` in the signature,
    which is not Python: the signature would be split at every comma.  Show the factory's
    call instead (``= AnalysisSettings()``)."""
    if signature is None or "<factory>" not in signature or not dataclasses.is_dataclass(obj):
        return None
    fields = {f.name: f for f in dataclasses.fields(obj)}

    def call(match: re.Match) -> str:
        factory = getattr(fields.get(match.group("name")), "default_factory", None)
        text = f"{factory.__name__}()" if hasattr(factory, "__name__") else "..."
        return f"{match.group('name')}{match.group('annotation') or ''}= {text}"

    return _FACTORY_DEFAULT.sub(call, signature), return_annotation


# -- links to the public names of objects defined in private modules -------------------------
# The code's annotations name where a class is defined (designer.model._model.Model); the
# reference documents it where users import it from (designer.model.Model).  This resolves
# such a link to the documented object that *is* the same Python object.


def _import_dotted(path: str):
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def _public_target(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    if not (target.startswith("designer.") or (node.get("py:module") or "").startswith("designer")):
        return None
    tail = target.rsplit(".", 1)[-1]
    domain = env.get_domain("py")
    candidates = [name for name in domain.objects if name == tail or name.endswith("." + tail)]
    if not candidates:
        return None
    wanted = _import_dotted(target) if "." in target else None
    if wanted is None:
        # a short name inside a designer page (``Model``): the module's own import of it
        module = node.get("py:module") or ""
        wanted = _import_dotted(f"{module}.{target}") if module else None
    if wanted is None:
        # ``Model.angle_states`` seen from another module: the one documented name ending so
        suffixed = [name for name in candidates if name.endswith("." + target)]
        # one object documented under two names (``designer.Pose``, its canonical
        # ``designer.model._model.Pose``) is one target: the public name
        objects = {id(_import_dotted(name)) for name in suffixed}
        if len(objects) == 1 and suffixed and _import_dotted(suffixed[0]) is not None:
            public = min(suffixed, key=lambda name: ("._" in name, len(name)))
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], public, node, contnode)
        return None
    for name in candidates:
        if _import_dotted(name) is wanted:
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], name, node, contnode)
    return None


# -- every public name is documented ---------------------------------------------------------


def _check_public_names(app, env) -> None:
    """Warn (an error under -W) for a name in the ``__all__`` of a documented module that the
    reference documents nowhere, so that a new export cannot be left out of the site."""
    domain = env.get_domain("py")
    documented = {}
    for name, entry in domain.objects.items():
        if entry.objtype != "module":
            obj = _import_dotted(name)
            if obj is not None:
                documented.setdefault(id(obj), name)
    for module_name, entry in list(domain.objects.items()):
        if entry.objtype != "module":
            continue
        module = importlib.import_module(module_name)
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name, None)
            if f"{module_name}.{name}" in domain.objects:
                continue
            if (inspect.isclass(obj) or inspect.isroutine(obj)) and id(obj) in documented:
                continue
            if not (inspect.isclass(obj) or inspect.isroutine(obj)):
                continue  # a constant re-exported from elsewhere: documented where it is defined
            _LOGGER.warning(
                "%s.%s is in %s.__all__ but documented nowhere in docs/api/",
                module_name,
                name,
                module_name,
                type="designer",
                subtype="api",
            )


def setup(app):
    app.connect("env-check-consistency", _check_public_names)
    app.connect("autodoc-process-docstring", _entries_one_per_line, priority=400)  # before napoleon (500)
    app.connect("autodoc-process-docstring", _keep_attribute_sentences, priority=410)
    app.connect("autodoc-process-docstring", _restore_attribute_sentences, priority=600)  # after napoleon
    app.connect("autodoc-skip-member", _skip_fields_documented_above)
    app.connect("autodoc-process-signature", _factory_defaults)
    app.connect("missing-reference", _public_target)


# -- HTML ------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"designer {release}"
html_theme_options = {"navigation_with_keys": True}
html_show_sourcelink = False
html_copy_source = False
