"""``residuals.png``: the residual analysis as MATLAB's ``resid`` draws it.

One row per output: the residual's autocorrelation over lags 1..M (left) and its
cross-correlation with each input over lags -M..M (right), each with its band
(shaded); lags outside the band are marked.
"""

from __future__ import annotations

from pathlib import Path

from .residual_analysis import CorrelationTest, ResidualAnalysis


def _panel(ax, test: CorrelationTest, title: str) -> None:  # noqa: ANN001 - a matplotlib Axes
    ax.axhspan(-test.band, test.band, color="C0", alpha=0.15, lw=0, label=f"band +-{test.band:.2g}")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.vlines(test.lags, 0.0, test.values, color="C0", lw=1.2)
    ax.plot(test.lags, test.values, "o", ms=3, color="C0")
    bad = [i for i, k in enumerate(test.lags) if int(k) in set(test.outside)]
    if bad:
        ax.plot(test.lags[bad], test.values[bad], "o", ms=5, color="C3", label="outside")
    ax.set_title(f"{title}: {'ok' if test.passed else 'FAILED'}", fontsize=9)
    ax.set_xlabel("lag [samples]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best", framealpha=0.6)


def write(path: Path, analysis: ResidualAnalysis, case_name: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = analysis.outputs
    columns = 1 + max((len(o.independence) for o in rows), default=0)
    fig, axes = plt.subplots(len(rows), columns, figsize=(3.6 * columns, 2.8 * len(rows)), squeeze=False)
    for i, o in enumerate(rows):
        w = o.whiteness
        _panel(axes[i][0], w, f"{o.output}: autocorrelation (Ljung-Box p {w.p_value:.2g})")
        axes[i][0].set_ylabel("correlation")
        for j, test in enumerate(o.independence, start=1):
            _panel(axes[i][j], test, f"{o.output} x {test.label.removeprefix('independence from ')}")
        for j in range(1 + len(o.independence), columns):
            axes[i][j].axis("off")
    failed = [f"{o.output} {t.label}" for o in rows for t in o.failures()]
    fig.suptitle(f"{case_name}: model adequate: {'yes' if analysis.adequate else 'no'}"
                 + (f" ({len(failed)} tests failed; the report names them and their lags)" if failed else ""),
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
