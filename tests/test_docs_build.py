"""The documentation builds warning-free (``sphinx-build -W -n``) with the examples in their
--quick form, the gallery pages show the examples' figures, and the API pages cover every
public name.

The build runs once per session on a copy of docs/, examples/ and the reference table (so
the checkout's own docs/_build and generated pages are left alone); html only, one process.
"""

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["shearjam.simulate", "shearjam.analysis", "shearjam.collapse", "shearjam.sweep"]
# examples that save a matplotlib figure, so their gallery page must show one
FIGURE_EXAMPLES = ["analyse_lammps_dump", "fit_collapse_from_table", "shear_a_packing", "tutorial"]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    src = tmp_path_factory.mktemp("docs-src")
    shutil.copytree(ROOT / "docs", src / "docs", ignore=shutil.ignore_patterns(
        "_build", "generated", "auto_examples", "sg_execution_times.rst", "__pycache__"))
    shutil.copytree(ROOT / "examples", src / "examples",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (src / "data" / "reference").mkdir(parents=True)
    shutil.copy(ROOT / "data" / "reference" / "results.csv", src / "data" / "reference")
    out = src / "html"
    env = dict(os.environ, SHEARJAM_DOCS_QUICK="1", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "-n", "--keep-going", "-q",
                           "-b", "html", "-j", "1", str(src / "docs"), str(out)],
                          cwd=src, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"docs build failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return out


def test_every_example_page_shows_its_output(built):
    examples = sorted(p.stem for p in (ROOT / "examples").glob("*.py"))
    assert "tutorial" in examples
    for name in examples:
        page = (built / "auto_examples" / f"{name}.html").read_text()
        assert "sphx-glr-script-out" in page, f"{name}: no captured output on its page"
    for name in FIGURE_EXAMPLES:
        figures = list((built / "_images").glob(f"sphx_glr_{name}_*.png"))
        assert figures, f"{name}: its gallery page shows no figure"
        page = (built / "auto_examples" / f"{name}.html").read_text()
        assert f"sphx_glr_{name}_001.png" in page
    # the gallery passed --quick: the tutorial printed its quick system size
    assert "128 disks" in (built / "auto_examples" / "tutorial.html").read_text()


def test_api_pages_cover_the_public_surface(built):
    from sphinx.util.inventory import InventoryFile

    with open(built / "objects.inv", "rb") as f:
        inventory = InventoryFile.load(f, "", os.path.join)
    documented = {name for entries in inventory.values() for name in entries}
    missing = [f"{pkg}.{name}" for pkg in PACKAGES
               for name in importlib.import_module(pkg).__all__
               if f"{pkg}.{name}" not in documented]
    import shearjam
    missing += [f"{module}.{name} (shearjam.{name})" for name, module in shearjam._EXPORTS.items()
                if f"{module}.{name}" not in documented]
    assert not missing, f"public names without an API entry: {missing}"
    top = (built / "api" / "generated" / "shearjam.html").read_text()
    absent = [name for name in shearjam._EXPORTS if f"{shearjam._EXPORTS[name]}.{name}" not in top]
    assert not absent, f"the shearjam page does not link {absent}"
