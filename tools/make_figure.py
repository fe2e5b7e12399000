"""Make the README's picture of the two spaces (docs/two_spaces.png) from a real run.

    python tools/make_figure.py [--out docs/two_spaces.png] [--updates 300]

Runs the NAO task kinematically for three phases of 100 PI² updates (two basis refits) and puts the
run's learning curve (weight space) beside its basis functions before and after each refit (basis
space), drawn by twospace_jax.plots.
"""

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

from twospace_jax import cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "two_spaces.png"))
    parser.add_argument("--updates", type=int, default=300, help="PI² updates of the run (3 phases; the figure's 300)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        code = cli.main(["run", str(ROOT / "configs" / "nao.yaml"), "--set", "sim.backend=kinematic",
                         "--set", f"pi2.n_updates={args.updates}", "--set", "twospace.n_phases=3",
                         "--set", "pi2.decay=0.99",
                         "--out", str(run), "--quiet"])
        assert code == 0
        fig, axes = plt.subplots(1, 2, figsize=(16, 5.5), gridspec_kw={"width_ratios": [1, 1.2]})
        for ax, name, title in zip(axes, ("learning_curve", "basis"), ("weight space: PI²", "basis space: GMM refit")):
            ax.imshow(mpimg.imread(run / "plots" / f"{name}.png"))
            ax.set_title(title, fontsize=14)
            ax.axis("off")
        fig.tight_layout()
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
