"""How far the soft choice of xi's lowest bin moves the committed xi values (read-only).

xi used to be the vertex of a parabola fitted around the lowest bin of C(x);
now it averages the vertices around the lowest bin and its two neighbours,
each weighted by the chance, given C's errors, that it is the lowest
(``correlation._soft_minima``).  This script reads every committed scene's
``corr.csv`` and ``result.json`` under ``--data`` (nothing is written there),
recomputes xi both ways from the stored C(x) and its errors
(``correlation._minimum`` without and with ``err``; the first equals the
stored ``xi``, checked), and prints per data set how many scenes move and by
how much, in d0 and in units of the scene's ``xi_err``.

    python benchmarks/xi_soft_choice_moves.py                # data/ of this checkout, ~3 s
    python benchmarks/xi_soft_choice_moves.py --data /tmp/copy_of_data

Prints markdown tables and a JSON object as the last line.
"""

import argparse
import glob
import json
import os

import numpy as np
import pandas as pd

from shearjam.analysis.correlation import _minimum

from calibrate_on_simulator import _md

HERE = os.path.dirname(os.path.abspath(__file__))


def moves(data):
    rows = []
    for path in sorted(glob.glob(os.path.join(data, "**", "corr.csv"), recursive=True)):
        folder = os.path.dirname(path)
        result = os.path.join(folder, "result.json")
        if not os.path.exists(result):
            continue
        with open(result) as fh:
            res = json.load(fh)
        table = pd.read_csv(path)
        x, c, err = (table[k].to_numpy(float) for k in ("x", "C_norm", "C_norm_err"))
        hard, soft = _minimum(c, x), _minimum(c, x, err=err)
        ob, sc = res["observables"], res["scene"]
        rows.append({"set": os.path.relpath(folder, data).split(os.sep)[0], "scene": os.path.relpath(folder, data),
                     "n": sc.get("n"), "phi": sc.get("phi"), "rate": sc.get("rate"),
                     "xi_stored": ob.get("xi", np.nan), "xi_err": ob.get("xi_err", np.nan),
                     "xi_hard": hard, "xi_soft": soft})
    df = pd.DataFrame(rows)
    df["move"] = df.xi_soft - df.xi_hard
    df["move_rel"] = df.move / df.xi_hard
    with np.errstate(invalid="ignore", divide="ignore"):
        df["move_in_err"] = np.where(df.xi_err > 0, df.move / df.xi_err, np.nan)
    return df


def summary(df):
    out = []
    for name, grp in list(df.groupby("set")) + [("all", df)]:
        a = grp.move.abs()
        out.append({"set": name, "scenes": len(grp), "moved": int((a > 1e-9).sum()),
                    "over_0.1_err": int((grp.move_in_err.abs() > 0.1).sum()),
                    "over_1_err": int((grp.move_in_err.abs() > 1).sum()),
                    "over_2_err": int((grp.move_in_err.abs() > 2).sum()),
                    "median_abs_move": float(a.median()), "p90_abs_move": float(a.quantile(0.9)),
                    "max_abs_move": float(a.max()), "max_abs_move_rel": float(grp.move_rel.abs().max()),
                    "max_abs_move_in_err": float(grp.move_in_err.abs().max())})
    return pd.DataFrame(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(HERE, "..", "data"), help="folder of committed scenes (read only)")
    ap.add_argument("--top", type=int, default=12, help="largest moves listed (default 12)")
    args = ap.parse_args(argv)
    df = moves(args.data)
    same = bool(np.allclose(df.xi_stored, df.xi_hard, rtol=1e-9, atol=0, equal_nan=True))
    summ = summary(df)
    top = df.assign(order=df.move_in_err.abs().fillna(-1)).sort_values("order", ascending=False).head(args.top)
    top = top[["scene", "xi_err", "xi_hard", "xi_soft", "move", "move_in_err"]]
    print(f"{len(df)} scenes; the hard rule reproduces the stored xi: {same}\n")
    print(_md(summ.to_dict("records"), list(summ.columns)))
    print()
    print(_md(top.to_dict("records"), list(top.columns)))
    print(json.dumps({"benchmark": "xi_soft_choice_moves", "scenes": len(df), "hard_equals_stored": same,
                      "summary": summ.to_dict("records"), "largest": top.to_dict("records")}))


if __name__ == "__main__":
    main()
