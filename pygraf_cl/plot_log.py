"""Loss curves of a `graf-cl train` run from its JSON-lines log.

    python -m pygraf_cl.plot_log LOG.jsonl OUT.png

One JSON object per line (docs/training.md, "Log"): iteration, loss_d_real,
loss_d_fake, loss_r1, loss_g, lr_g, lr_d, min_scale, noise_std, it_per_s,
seconds (other keys are ignored). Draws four panels against the iteration: D's and G's losses (with a
running mean once there are many points), the R1 term, the learning rates,
and the patch scale and density-noise schedules. Keys a log lacks are left
out; a line that is not a JSON object, or a log without iterations, gives a
one-line error naming the file and line, and exit code 2. OUT is written
atomically (any format matplotlib knows, from its extension).
"""
import json
import math
import os
import sys
import tempfile

LOSSES = (("loss_d_real", "D real"), ("loss_d_fake", "D fake"), ("loss_g", "G"))
PANELS = (
    ("GAN losses (BCE with logits)", LOSSES, "linear"),
    ("R1 penalty (as added to D's loss)", (("loss_r1", "R1"),), "log"),
    ("learning rates", (("lr_g", "G"), ("lr_d", "D")), "log"),
    ("schedules", (("min_scale", "patch min scale"), ("noise_std", "density noise std")), "linear"),
)


class LogError(Exception):
    pass


def read_log(path):
    """The log as {key: [(iteration, value), …]} (non-numeric values skipped)."""
    try:
        f = open(path, encoding="utf-8")
    except FileNotFoundError:
        raise LogError(f"{path}: no such file")
    except OSError as e:
        raise LogError(f"{path}: cannot read ({e.strerror or e})")
    series = {}
    with f:
        for number, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except ValueError as e:
                raise LogError(f"{path}:{number}: not JSON ({e.msg})")
            if not isinstance(row, dict):
                raise LogError(f"{path}:{number}: a {type(row).__name__}, expected a JSON object")
            it = row.get("iteration")
            if not isinstance(it, (int, float)) or isinstance(it, bool):
                raise LogError(f"{path}:{number}: no numeric 'iteration'")
            for key, value in row.items():
                if key != "iteration" and isinstance(value, (int, float)) and not isinstance(value, bool):
                    series.setdefault(key, []).append((it, float(value)))
    if not series:
        raise LogError(f"{path}: no logged iterations")
    return series


def _running_mean(values, window):
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v
        if i >= window:
            total -= values[i - window]
        out.append(total / min(i + 1, window))
    return out


def plot(series, out_path, title=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(8, 10), sharex=True)
    for ax, (name, keys, scale) in zip(axes, PANELS):
        drawn = False
        for key, label in keys:
            points = [(i, v) for i, v in series.get(key, []) if math.isfinite(v) and (scale != "log" or v > 0)]
            if not points:
                continue
            its, values = zip(*points)
            window = max(1, len(values) // 50) if key.startswith("loss_") else 1
            if window > 1:  # noisy GAN losses: raw faintly, the running mean on top
                line, = ax.plot(its, values, linewidth=0.5, alpha=0.35)
                ax.plot(its, _running_mean(list(values), window), color=line.get_color(), label=label)
            else:  # schedules are staircases
                ax.plot(its, values, label=label, marker="." if len(values) < 30 else None,
                        drawstyle="default" if key.startswith("loss_") else "steps-post")
            drawn = True
        ax.set_title(name, fontsize=10)
        if drawn:
            ax.set_yscale(scale)
            ax.legend(fontsize=8, loc="best")
        else:
            ax.text(0.5, 0.5, "not in the log", ha="center", va="center", transform=ax.transAxes, color="grey")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("iteration")
    speed = [v for _, v in series.get("it_per_s", []) if math.isfinite(v)]
    if title or speed:
        fig.suptitle((title or "") + (f"  ({sorted(speed)[len(speed) // 2]:.2f} it/s median)" if speed else ""))
    fig.tight_layout()
    ext = os.path.splitext(out_path)[1] or ".png"
    folder = os.path.dirname(os.path.abspath(out_path))
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(out_path) + ".tmp-", suffix=ext, dir=folder)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=100)
        os.replace(tmp, out_path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] in ("-h", "--help"):
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        series = read_log(argv[0])
        plot(series, argv[1], title=os.path.basename(argv[0]))
    except LogError as e:
        print(f"plot_log: error: {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:  # an unwritable folder, an extension matplotlib lacks
        print(f"plot_log: error: {argv[1]}: {getattr(e, 'strerror', None) or e}", file=sys.stderr)
        return 2
    n = max(len(v) for v in series.values())
    print(f"plot_log: wrote {argv[1]} ({n} logged iterations)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
