"""
Fit phi_J and the critical exponents to a table of flow curves.
===============================================================

Makes a synthetic table (the kind of table an experiment or another code
would give: phi, rate, value, error; ragged rates), writes it as CSV, reads
it back and fits the two-branch scaling collapse of the pressure and the
diffusion coefficient, each alone and jointly (sharing phi_J), then saves the
collapse figure.  Replace the CSV by your own table.  Run it::

    python examples/fit_collapse_from_table.py [--quick] [--out DIR]
"""

import argparse
import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from shearjam.collapse import fit_collapse, fit_joint_collapse, synthetic_table  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=(__doc__ or "").strip().partition("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller tables, no bootstrap")
    ap.add_argument("--out", default=None, help="folder for the CSV and figure (default: a temp dir)")
    args = ap.parse_args(argv)
    out = args.out or tempfile.mkdtemp(prefix="shearjam-collapse-")
    os.makedirs(out, exist_ok=True)
    n_points = 100 if args.quick else 300
    bootstrap = 0 if args.quick else 200

    # a table as a user would bring it (true phi_J = 0.8433, kappa = 1.1, mu = 3.5)
    flow = synthetic_table("pressure", n_points=n_points, noise=0.03, seed=1)
    flow = flow.rename(columns={"value": "pressure", "value_err": "pressure_err"})
    csv = os.path.join(out, "flow_curves.csv")
    flow.drop(columns="value_true").to_csv(csv, index=False)
    table = pd.read_csv(csv)

    res_p = fit_collapse(table, "pressure", value_col="pressure", error_col="pressure_err",
                         bootstrap=bootstrap, seed=0)
    print(res_p.report())

    diff = synthetic_table("diffusion", n_points=n_points, noise=0.03, seed=2)
    res_d = fit_collapse(diff, "diffusion", error_col="value_err", rate_max=0.05, seed=0)
    print(res_d.report())

    joint = fit_joint_collapse({"pressure": {"table": table, "value_col": "pressure",
                                             "error_col": "pressure_err"},
                                "diffusion": {"table": diff, "error_col": "value_err"}}, seed=0)
    print(joint.report())
    print(f"phi_J: pressure {res_p.values['phi_J']:.5f} +/- {res_p.stderr['phi_J']:.1g}, "
          f"diffusion {res_d.values['phi_J']:.5f} +/- {res_d.stderr['phi_J']:.1g}, "
          f"joint {joint.values['phi_J']:.5f} +/- {joint.stderr['phi_J']:.1g} (truth 0.8433)")

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    joint.plot(ax=axes)
    fig.tight_layout()
    png = os.path.join(out, "collapse.png")
    fig.savefig(png, dpi=120)
    print(f"wrote {csv} and {png}")


if __name__ == "__main__":
    main()
