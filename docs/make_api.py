"""Generate docs/api.md, the API reference, from the docstrings.

    python docs/make_api.py            # rewrites docs/api.md
    python docs/make_api.py --check    # exit 1 if docs/api.md is out of date

For every public module below, every name in its ``__all__`` (or, lacking
one, every public function and class defined there) is listed with its
signature and docstring; public methods and properties of classes follow.
"""

import argparse
import importlib
import inspect
import os
import sys

MODULES = [
    "shearjam",
    "shearjam.simulate",
    "shearjam.analysis",
    "shearjam.collapse",
    "shearjam.sweep",
    "shearjam.sweep.scene",
    "shearjam.sweep.sweep",
    "shearjam.sweep.runner",
    "shearjam.sweep.folder",
    "shearjam.sweep.figures",
    "shearjam.sweep.atomic",
    "shearjam.frame",
    "shearjam.system",
    "shearjam.errors",
]

HERE = os.path.dirname(os.path.abspath(__file__))


def _signature(obj):
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(...)"


def _doc(obj):
    doc = inspect.getdoc(obj) or "(no docstring)"
    return doc.strip()


def _block(text):
    # numpydoc underlines would turn into Markdown headings: keep docstrings verbatim
    return ["```text", text, "```", ""]


def _public_names(module):
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, v in vars(module).items()
                 if not n.startswith("_") and (inspect.isfunction(v) or inspect.isclass(v))
                 and getattr(v, "__module__", "") == module.__name__]
    return sorted(names)


def _class_members(cls):
    out = []
    for name, member in sorted(vars(cls).items()):
        if name.startswith("_"):
            continue
        if isinstance(member, property):
            out.append((name, "property", "", _doc(member)))
        elif isinstance(member, (classmethod, staticmethod)):
            fn = member.__func__
            out.append((name, "classmethod" if isinstance(member, classmethod) else "staticmethod",
                        _signature(fn), _doc(fn)))
        elif inspect.isfunction(member):
            out.append((name, "method", _signature(member), _doc(member)))
    return out


def render():
    lines = ["# API reference", "",
             "Generated from the docstrings by `python docs/make_api.py`; do not edit by hand.", ""]
    seen = set()
    for modname in MODULES:
        try:
            module = importlib.import_module(modname)
        except Exception as exc:  # a part under construction must not break the others
            lines += [f"## `{modname}`", "", f"(could not import: {exc})", ""]
            continue
        lines += [f"## `{modname}`", ""] + _block(_doc(module))
        for name in _public_names(module):
            try:
                obj = getattr(module, name)
            except AttributeError:
                continue
            if not (inspect.isclass(obj) or callable(obj)):
                continue
            key = (getattr(obj, "__module__", None), getattr(obj, "__qualname__", name))
            where = f"{key[0]}.{key[1]}"
            if key in seen:
                lines += [f"- `{modname}.{name}`: see `{where}`", ""]
                continue
            seen.add(key)
            kind = "class" if inspect.isclass(obj) else "function"
            lines += [f"### {kind} `{modname}.{name}{_signature(obj)}`", ""] + _block(_doc(obj))
            if inspect.isclass(obj):
                for mname, mkind, sig, doc in _class_members(obj):
                    first = doc.splitlines()[0] if doc else ""
                    lines.append(f"- {mkind} `{mname}{sig}`: {first}")
                lines.append("")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    text = render()
    path = os.path.join(HERE, "api.md")
    if args.check:
        with open(path) as fh:
            return 0 if fh.read() == text else 1
    with open(path + ".tmp", "w") as fh:
        fh.write(text)
    os.replace(path + ".tmp", path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
