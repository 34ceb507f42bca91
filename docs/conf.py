"""Sphinx configuration of the shearjam documentation.

Full build (from the repository root; examples run in full, a few minutes)::

    python -m sphinx -W -n -b html docs docs/_build/html

Quick build (examples in their ``--quick`` form; what tests/test_docs_build.py runs)::

    SHEARJAM_DOCS_QUICK=1 python -m sphinx -W -n -b html -j 1 docs docs/_build/html-quick
"""

import importlib
import inspect
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))                # this checkout's shearjam, not an installed one
sys.path.insert(0, str(DOCS))                # gallery_argv, named below by its import path

import shearjam  # noqa: E402
from numpydoc.xref import DEFAULT_LINKS  # noqa: E402
from sphinx.pycode import ModuleAnalyzer  # noqa: E402

project = "shearjam"
author = "the shearjam authors"
copyright = "the shearjam authors"
release = version = shearjam.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = ["_build"]
nitpicky = True

# ---- MyST: the hand-written pages are Markdown ------------------------------------------
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

# ---- API: autosummary stubs from each package's __all__, numpydoc docstrings ----------
autosummary_generate = True
autosummary_ignore_module_all = False        # a package's public surface is its __all__
autosummary_imported_members = False       # modules without __all__: only what they define
#: the packages and modules whose public surface the API pages document (api/index.md)
PUBLIC_MODULES = ["shearjam.simulate", "shearjam.analysis", "shearjam.collapse", "shearjam.sweep",
                  "shearjam.analysis.observables", "shearjam.analysis.convergence",
                  "shearjam.frame", "shearjam.system", "shearjam.errors"]


def _public_names(module):
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, v in vars(module).items() if not n.startswith("_")
                 and (inspect.isclass(v) or inspect.isfunction(v))
                 and v.__module__ == module.__name__]
    return list(names)


def _documented_names():
    """``{implementation path: documented path}`` of every public name.

    Docstrings may name an object where it is defined (``shearjam.sweep.runner.run_scene``)
    or where shearjam re-exports it (``shearjam.OverdampedShear``); the API pages document
    each object once, under the package that exports it.
    """
    where = {}
    for modname in PUBLIC_MODULES:
        module = importlib.import_module(modname)
        for name in _public_names(module):
            obj = getattr(module, name)
            documented = f"{modname}.{name}"
            impl = getattr(obj, "__module__", None)
            qualname = getattr(obj, "__qualname__", None)
            if impl and qualname and (inspect.isclass(obj) or inspect.isfunction(obj)):
                where.setdefault(f"{impl}.{qualname}", documented)
    for name, modname in shearjam._EXPORTS.items():
        where[f"shearjam.{name}"] = f"{modname}.{name}"
    return where


DOCUMENTED = _documented_names()


def _module_data(modname):
    """Names in a package's ``__all__`` that are data (not classes, functions, modules)."""
    module = importlib.import_module(modname)
    return [n for n in getattr(module, "__all__", [])
            if not (inspect.isclass(getattr(module, n)) or callable(getattr(module, n))
                    or inspect.ismodule(getattr(module, n)))]


# the top-level page lists shearjam's lazy re-exports next to where each is documented;
# data constants re-exported by a package (OBSERVABLES, FORMS) get pages like its functions
autosummary_context = {
    "shearjam_exports": dict(shearjam._EXPORTS),
    "module_data": {m: _module_data(m) for m in PUBLIC_MODULES},
}
autodoc_typehints = "none"                   # types are in the numpydoc sections
autodoc_member_order = "bysource"
autodoc_default_options = {"inherited-members": False}

numpydoc_show_class_members = False          # the class template lists members itself
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = True
# only the names below become links; free-text types ("path", "tuple of float") stay text
numpydoc_xref_ignore = "all"
numpydoc_xref_aliases = {
    # numpydoc's defaults point at the Python and NumPy inventories, which are not here
    # (they would print as "python:float"): builtins and numpy terms stay plain words
    **{word: word for word in DEFAULT_LINKS},
    "Frame": "shearjam.frame.Frame",
    "Scene": "shearjam.sweep.Scene",
    "Sweep": "shearjam.sweep.Sweep",
    "Trajectory": "shearjam.analysis.Trajectory",
    "SoftDisks": "shearjam.simulate.SoftDisks",
    "OverdampedShear": "shearjam.simulate.OverdampedShear",
    "ScalingForm": "shearjam.collapse.ScalingForm",
    "CollapseResult": "shearjam.collapse.CollapseResult",
}
numpydoc_validation_checks = set()

# References to third-party objects (today: the ASE base classes of SoftDisks and
# OverdampedShear, shown by :show-inheritance:).  The build needs no network, so it has no
# intersphinx inventories: these stay plain text instead of links.
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|pandas|ase|lmfit|matplotlib|dask|distributed|scipy|MDAnalysis"
               r"|tidynamics|numba)(\..*)?"),
]

# ---- the example gallery: examples/ executed, figures and output on each page ----------
sphinx_gallery_conf = {
    "examples_dirs": [str(ROOT / "examples")],
    "gallery_dirs": ["auto_examples"],
    "filename_pattern": r"\.py$",            # run every example, not only plot_*.py
    "reset_argv": "gallery_argv.example_argv",
    "run_stale_examples": True,              # a quick build must never leave its pages to a full one
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "backreferences_dir": None,
    "show_memory": False,
    "min_reported_time": 10**9,
    "write_computation_times": False,
    "image_scrapers": ("matplotlib",),
    "matplotlib_animations": False,
}



def resolve_documented(app, env, node, contnode):
    """Resolve a reference to an implementation path or top-level alias (see DOCUMENTED)."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip(".~")
    candidates = [target]
    if node.get("py:module") and not target.startswith("shearjam."):
        candidates.append(f"{node['py:module']}.{target}")
    if "." not in target:
        # a bare name (a summary line shown on another module's page): unique public names only
        matches = {d for d in DOCUMENTED.values() if d.rsplit(".", 1)[-1] == target}
        candidates += sorted(matches) if len(matches) == 1 else []
    for candidate in candidates:
        parts = candidate.split(".")
        # the longest documented prefix: a method or attribute keeps its tail
        for cut in range(len(parts), 1, -1):
            head = ".".join(parts[:cut])
            if head in DOCUMENTED or head in DOCUMENTED.values():
                new = ".".join([DOCUMENTED.get(head, head)] + parts[cut:])
                return env.get_domain("py").resolve_xref(
                    env, node["refdoc"], app.builder, node["reftype"], new, node, contnode)
    return None


def reexported_data_doc(app, what, name, obj, options, lines):
    """A constant re-exported by a package gets the ``#:`` comment of its defining module.

    autodoc reads ``#:`` comments only in the module it documents, so for
    ``shearjam.sweep.OBSERVABLES`` it would fall back to the docstring of ``tuple``.
    """
    if what != "data":
        return
    package, _, attr = name.rpartition(".")
    for modname, module in sorted(sys.modules.items()):
        if modname.startswith(package + ".") and getattr(module, attr, None) is obj:
            doc = ModuleAnalyzer.for_module(modname).find_attr_docs().get(("", attr))
            if doc:
                lines[:] = list(doc)
                return


def setup(app):
    app.connect("missing-reference", resolve_documented)
    app.connect("autodoc-process-docstring", reexported_data_doc)


# ---- theme ---------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"shearjam {version}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path = []
html_show_sourcelink = False
