"""``stabfit demo OUTDIR``: synthesize a seed-like run and put it through the pipeline."""

import json

import numpy as np
from scipy.integrate import solve_ivp

import fitting
from stabfit._io import atomic_directory, check_writable

# The Note's Table 1, simulation column, on the seed rig of DESIGN.md.
TABLE1 = {"Cma0": -60.0, "Cma2": 0.1, "Cmq0": -1500.0, "Cmq2": -2.5,
          "Cnb0": 40.0, "Cnb2": 0.05, "Cnr0": -1500.0, "Cnr2": 7.0}  # fmt: skip


def register(sub):
    """Add the ``demo`` sub-command."""
    p = sub.add_parser(
        "demo",
        help="synthesize a seed-like run and fit it",
        description="Synthesize a 3 s release with the Note's Table-1 inputs on the seed rig "
        "(0.03 deg measurement noise), fit it and compare with the truth.",
    )
    p.add_argument("outdir", metavar="OUTDIR", help="output folder (must not exist)")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--force", action="store_true", help="replace an existing OUTDIR")
    p.set_defaults(handler=run)


def _truth(rig, t, x0):
    model = fitting.build_model()
    theta = model.vector(fitting.coefficients_to_K(TABLE1, rig))

    def rhs(tt, x):
        a = model.accelerations(tt, x, theta)
        return [x[1], a[0], x[3], a[1]]

    return solve_ivp(rhs, (t[0], t[-1]), x0, method="DOP853", t_eval=t, rtol=1e-12, atol=1e-14).y.T


def run(args):
    """Synthesize, fit, write angles.csv and fit.json, print the comparison."""
    check_writable(args.outdir, args.force)
    rig = fitting.default_rig()
    t = np.arange(750) / 250.0
    X = _truth(rig, t, np.radians([28.0, 0.0, 28.0, 0.0]))
    rng = np.random.default_rng(args.seed)
    noise = np.radians(0.03)
    record = fitting.record_from_arrays(
        t, X[:, 0] + rng.normal(0, noise, len(t)), X[:, 2] + rng.normal(0, noise, len(t)),
        name="angles",
    )  # fmt: skip
    result = fitting.fit(record, rig)
    with atomic_directory(args.outdir, args.force) as tmp:
        (tmp / "angles.csv").write_text(
            fitting.record_csv(record, comments=[f"stabfit demo, seed {args.seed}"])
        )
        (tmp / "fit.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    print(result.report())
    if result:
        print("\ntruth vs estimate (Note's Table 1, simulation column):")
        for name, value in TABLE1.items():
            estimate, std = result.coefficients[name]
            print(f"  {name:<6}{value:>10.4g}{estimate:>12.5g} ± {std:.2g}")
    print(f"\nwrote {args.outdir}/angles.csv and fit.json")
    return 0 if result else 3
