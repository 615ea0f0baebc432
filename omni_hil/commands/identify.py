"""``omni-hil identify``: its command line, its report (the parameters, the residuals) and its
exit codes; the fit is omni_hil.tools.identify."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from omni_hil.commands._common import out_dir
from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, EXIT_USAGE, positive_hz, positive_rad_s

NAME = "identify"
HELP = "the unit's dynamics from its logs: twin.yaml, identification.json, figures"
DESCRIPTION = (
    "The unit's dynamics (the base parameters of the model linear in them) fitted by least squares "
    "to its logs, validated on --validate's. Prints the parameters with their standard errors and "
    "the residuals; writes DIR/identification.json, DIR/twin.yaml (the plant for the emulator) and "
    "DIR/identify_*.png. Seconds. Exit 1 when no twin could be made or its mass matrix is not positive definite.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="logs to fit (.mcap)")
    p.add_argument("--validate", action="extend", nargs="+", default=[], metavar="LOG",
                   help="logs to validate on (not fitted)")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--cutoff-hz", type=positive_hz, default=6.0, metavar="HZ",
                   help="the zero-phase low-pass on θ and τ before differentiating (default 6)")
    p.add_argument("--min-speed", type=positive_rad_s, default=0.1, metavar="RAD_S", dest="min_speed",
                   help="a joint's equation is used where it moves at least this fast (default 0.1 rad/s)")
    p.add_argument("--offsets", action="store_true", help="also fit a constant torque offset per joint")


def main(args: argparse.Namespace) -> int:
    from omni_hil.control.metrics import json_safe
    from omni_hil.tools import identify

    out = out_dir(args.out, "identify")
    if out is None:
        return EXIT_USAGE
    opts = identify.Options(cutoff_hz=args.cutoff_hz, min_speed_rad_s=args.min_speed, offsets=args.offsets)
    try:
        r = identify.identify([Path(p) for p in args.logs], [Path(p) for p in args.validate], opts)
    except identify.IdentifyError as exc:
        print(f"omni-hil identify: {exc}", file=sys.stderr)
        return EXIT_USAGE
    s = identify.summary(r)
    (out / "identification.json").write_text(json.dumps(json_safe(s), indent=2) + "\n", encoding="utf-8")
    print(f"omni-hil identify: {s['samples']} samples from {len(s['sources'])} log(s), cond(Y) {s['cond_Y']:.1f} "
          f"({s['conditioning'].split(':')[0]})")
    for name, v in s["parameters"].items():
        rel = v["relative_standard_error"]
        print(f"  {name:<10} {v['value']:>12.5g} {v['unit']:<10} ± {v['standard_error']:.2g}"
              + (f" ({rel * 100:.1f} %)" if rel is not None else ""))
    for what in ("fitting", "validation"):
        res = s[what]
        if res is not None:
            print(f"  {what + ' residual':<22} " + ", ".join(
                "— (no sample moves)" if math.isnan(a) else f"{a * 1e3:.2f} mN·m ({b * 100:.1f} %)"
                for a, b in zip(res["residual_rms_nm"], res["relative_error"])))
    print(f"  M(θ) positive definite  {s['mass_matrix_positive_definite']} (min eigenvalue "
          f"{s['mass_matrix_min_eigenvalue']:.3g} kg·m² over the fitted poses and the joint ranges)")
    print(f"wrote {out / 'identification.json'}")
    if r["twin"] is not None:
        identify.write_twin(r, out / "twin.yaml")
        print(f"wrote {out / 'twin.yaml'}")
    else:
        print(f"omni-hil identify: no twin.yaml: {r['no_twin_reason']}", file=sys.stderr)
    for f in identify.draw(r, out):
        print(f"wrote {f}")
    return EXIT_OK if r["twin"] is not None and s["mass_matrix_positive_definite"] else EXIT_FAIL
