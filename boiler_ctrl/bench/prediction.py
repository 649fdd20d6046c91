"""``boiler-ctrl bench prediction``: the paper's Table 2 and error-compensation study, on our data.

Chronological split 70 / 15 / 15 (train / validation / test). Every model is chosen on the
validation block and scored once on the test block. MSE and MAPE are averaged over each catalog
group of targets (targets in no group form one more), whatever the plant; persistence ("next
value = current value") and ridge on type C features are scored on the same test rows as the
linear SVR of type C. The paper's figures are shown only beside a group whose signals are the
paper's quantities (every member of kind ``zone_temperature`` in degC, or ``flue_o2``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.bench import machine_info, write_results
from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.features import DataType, TrainingSet, training_set
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.model import mape_pct
from boiler_ctrl.core.training import RIDGE_ALPHAS, SPLIT, Standardiser, fit_models, grid_search, split_rows

WINDOW_SIZES = (1, 2, 3, 5, 10, 20, 30, 50, 75, 100, 150, 200, 300, 500)
RBF_TRAIN_ROWS = 3000  # exact kernel SVR is O(n^2) in memory and time: the most recent rows only
PAPER_TABLE_TEMPERATURE = {
    "SVR (linear) A": (975.3, 2.06),
    "SVR (linear) B": (289.2, 1.12),
    "SVR (linear) C": (164.8, 0.82),
    "SVR (RBF) A": (1860.1, 2.88),
    "SVR (RBF) B": (1199.8, 2.24),
    "SVR (RBF) C": (246.6, 1.01),
    "NN A": (1268.8, 2.55),
    "NN B": (344.4, 1.23),
    "NN C": (181.0, 0.87),
    "RNN B": (635.6, 1.89),
    "LSTM B": (841.7, 1.98),
}


PAPER_COMPENSATION_PCT = {"zone_temperature": 7.4, "flue_o2": 3.4}  # MSE reduction at S = 50


def _groups(catalog: Catalog) -> dict[str, np.ndarray]:
    """Target index arrays per catalog group of targets; the targets in no group as ``other_targets``."""
    targets = list(catalog.targets)
    groups = {
        name: np.array([targets.index(m) for m in group.members])
        for name, group in catalog.groups.items()
        if group.role is Role.TARGET
    }
    grouped = {int(k) for idx in groups.values() for k in idx}
    rest = [k for k in range(len(targets)) if k not in grouped]
    if rest:
        groups["other_targets" if groups else "targets"] = np.array(rest)
    return groups


def paper_kind(catalog: Catalog, members: np.ndarray) -> str:
    """The paper's quantity a group of targets is (``zone_temperature`` in degC, ``flue_o2``), or ''."""
    signals = [catalog.signal(catalog.targets[int(k)]) for k in members]
    kinds = {s.kind for s in signals}
    if kinds == {"zone_temperature"} and all(s.unit == "degC" for s in signals):
        return "zone_temperature"
    return "flue_o2" if kinds == {"flue_o2"} else ""


def _scores(y: np.ndarray, predicted: np.ndarray, groups: dict[str, np.ndarray]) -> dict[str, float]:
    out: dict[str, float] = {}
    for label, idx in groups.items():
        out[f"{label}_mse"] = float(np.mean((y[:, idx] - predicted[:, idx]) ** 2))
        out[f"{label}_mape_pct"] = float(np.mean([mape_pct(y[:, k], predicted[:, k]) for k in idx]))
    return out


def _split(ts: TrainingSet, rows: np.ndarray) -> TrainingSet:
    keep = np.isin(ts.rows, rows)
    return TrainingSet(ts.x[keep], ts.y[keep], ts.rows[keep])


def _rbf_svr(train: TrainingSet, val: TrainingSet, test: TrainingSet) -> np.ndarray:
    from sklearn.svm import SVR

    train = TrainingSet(train.x[-RBF_TRAIN_ROWS:], train.y[-RBF_TRAIN_ROWS:], train.rows[-RBF_TRAIN_ROWS:])
    sx = Standardiser.fit(train.x)
    predictions = []
    for k in range(train.y.shape[1]):
        sy = Standardiser.fit(train.y[:, k : k + 1])
        best: tuple[float, Any] | None = None
        for c in (1.0, 10.0):
            svr = SVR(kernel="rbf", C=c, epsilon=0.05, gamma="scale").fit(
                sx.apply(train.x), sy.apply(train.y[:, k : k + 1])[:, 0]
            )
            mse = float(np.mean((sy.apply(val.y[:, k : k + 1])[:, 0] - svr.predict(sx.apply(val.x))) ** 2))
            if best is None or mse < best[0]:
                best = (mse, svr)
        assert best is not None
        predictions.append(best[1].predict(sx.apply(test.x)) * sy.scale[0] + sy.mean[0])
    return np.stack(predictions, axis=1)


def _mlp(train: TrainingSet, val: TrainingSet, test: TrainingSet) -> np.ndarray:
    from sklearn.neural_network import MLPRegressor

    sx, sy = Standardiser.fit(train.x), Standardiser.fit(train.y)
    best: tuple[float, Any] | None = None
    for hidden in (16, 64):
        net = MLPRegressor(
            hidden_layer_sizes=(hidden,),
            activation="tanh",
            alpha=1e-3,
            early_stopping=True,
            max_iter=300,
            random_state=0,
        ).fit(sx.apply(train.x), sy.apply(train.y))
        mse = float(np.mean((sy.apply(val.y) - net.predict(sx.apply(val.x))) ** 2))
        if best is None or mse < best[0]:
            best = (mse, net)
    assert best is not None
    return np.asarray(best[1].predict(sx.apply(test.x)) * sy.scale + sy.mean)


def _recurrent_unavailable() -> str | None:
    try:
        import torch  # noqa: F401
    except ImportError:
        return "not run: torch is not installed (optional extra: make extras, the CPU build of torch)"
    return None


SEQUENCE_TICKS = 8  # how many past frames the recurrent models read


def _sequences(history: PlantHistory, catalog: Catalog, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Type B input as a sequence: for each target row r, frames r-L..r-1 (all signals) with the
    controllables of r appended to the last step; the targets of r. Rows whose window crosses a
    gap or a bad row are left out, as for the other models."""
    from boiler_ctrl.core.features import usable_rows

    ok = usable_rows(history, catalog)
    segment = history.segment_ids(catalog.tick_s) * (len(history) + 1) + np.cumsum(~ok)
    keep = [
        r
        for r in rows
        if r >= SEQUENCE_TICKS and ok[r] and ok[r - SEQUENCE_TICKS] and segment[r - SEQUENCE_TICKS] == segment[r]
    ]
    rows = np.array(keep, dtype=np.intp)
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    window = history.values[rows[:, None] + np.arange(-SEQUENCE_TICKS, 0)[None, :]]  # (n, L, signals)
    u_next = np.zeros((rows.size, SEQUENCE_TICKS, u_cols.size))
    u_next[:, -1, :] = history.values[rows][:, u_cols]
    return np.concatenate([window, u_next], axis=2), history.values[rows][:, y_cols]


def _recurrent(
    kind: str,
    history: PlantHistory,
    catalog: Catalog,
    train_rows: np.ndarray,
    val_rows: np.ndarray,
    test_rows: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """A one-layer RNN (tanh) or LSTM, 32 hidden units, a linear read-out of all targets, Adam,
    early stopping on the validation block. Returns (test targets, test predictions)."""
    import torch

    torch.manual_seed(0)
    x_train, y_train = _sequences(history, catalog, train_rows)
    x_val, y_val = _sequences(history, catalog, val_rows)
    x_test, y_test = _sequences(history, catalog, test_rows)
    sx = Standardiser.fit(x_train.reshape(-1, x_train.shape[2]))
    sy = Standardiser.fit(y_train)

    def tensor(a: np.ndarray) -> torch.Tensor:
        return torch.tensor(a, dtype=torch.float32)

    xt, yt = tensor(sx.apply(x_train)), tensor(sy.apply(y_train))
    xv, yv = tensor(sx.apply(x_val)), tensor(sy.apply(y_val))
    cell = torch.nn.LSTM if kind == "lstm" else torch.nn.RNN
    recurrent = cell(input_size=xt.shape[2], hidden_size=32, batch_first=True)
    readout = torch.nn.Linear(32, yt.shape[1])
    params = list(recurrent.parameters()) + list(readout.parameters())
    optimiser = torch.optim.Adam(params, lr=3e-3)

    def forward(x: torch.Tensor) -> torch.Tensor:
        out, _ = recurrent(x)
        return readout(out[:, -1, :])

    best, best_state, patience = np.inf, None, 0
    for _epoch in range(40):
        order = torch.randperm(xt.shape[0])
        for start in range(0, xt.shape[0], 256):
            batch = order[start : start + 256]
            optimiser.zero_grad()
            loss = torch.nn.functional.mse_loss(forward(xt[batch]), yt[batch])
            loss.backward()
            optimiser.step()
        with torch.no_grad():
            val = float(torch.nn.functional.mse_loss(forward(xv), yv))
        if val < best - 1e-4:
            best, patience = val, 0
            best_state = [p.detach().clone() for p in params]
        else:
            patience += 1
            if patience >= 5:
                break
    if best_state is not None:
        with torch.no_grad():
            for p, saved in zip(params, best_state, strict=True):
                p.copy_(saved)
    with torch.no_grad():
        predicted = forward(tensor(sx.apply(x_test))).numpy()
    return y_test, predicted * sy.scale + sy.mean


def compensation_study(
    errors: np.ndarray, segments: np.ndarray, window_sizes: tuple[int, ...] = WINDOW_SIZES
) -> dict[int, np.ndarray]:
    """MSE reduction (%) per target for each window S: error ``e_t - mean(e_{t-S..t-1})`` within a segment.

    ``errors``: (n, targets) uncompensated test errors in time order; ``segments``: (n,) ids, a new id
    where ticks are not consecutive (the compensator resets there, as it does at run time).
    """
    base = np.mean(errors**2, axis=0)
    out: dict[int, np.ndarray] = {}
    for s in window_sizes:
        compensated = errors.copy()
        for seg in np.unique(segments):
            idx = np.flatnonzero(segments == seg)
            e = errors[idx]
            csum = np.vstack([np.zeros(e.shape[1]), np.cumsum(e, axis=0)])
            t = np.arange(len(idx))
            start = np.maximum(t - s, 0)
            count = t - start
            mean = np.where(count[:, None] > 0, (csum[t] - csum[start]) / np.maximum(count, 1)[:, None], 0.0)
            compensated[idx] = e - mean
        out[s] = 100.0 * (base - np.mean(compensated**2, axis=0)) / base
    return out


def run(
    history: PlantHistory,
    catalog: Catalog,
    out: Path,
    progress: Callable[[int], None] | None = None,
    *,
    source: str = "the twin's history",
) -> dict[str, Any]:
    groups = _groups(catalog)
    # the split ``train`` gives its verdict on: the same test rows, so the two agree on the same data
    train_rows, val_rows, test_rows = split_rows(history, SPLIT)
    rows: list[dict[str, Any]] = []
    linear_c: tuple[Any, TrainingSet] | None = None

    def tick() -> None:
        if progress is not None:
            progress(1)

    for data_type in DataType:
        start = time.perf_counter()
        search = grid_search(history, catalog, data_type, train_rows, val_rows, test_rows=test_rows)
        model = fit_models(history, catalog, search, data_type, train_rows, source="bench")
        ts = training_set(history, catalog, model.layout)
        test = _split(ts, test_rows)
        rows.append(
            {
                "model": f"SVR (linear) {data_type.value}",
                "lags": search.lags,
                "seconds": time.perf_counter() - start,
                **_scores(test.y, model.predict(test.x), groups),
            }
        )
        if data_type is DataType.C:
            linear_c = (model, test)
            rows += _baselines(history, catalog, ts, train_rows, test, groups, search.lags)
        tick()
        layout = model.layout
        ts = training_set(history, catalog, layout)
        train, val, test = _split(ts, train_rows), _split(ts, val_rows), _split(ts, test_rows)
        for label, fit in (("SVR (RBF)", _rbf_svr), ("NN", _mlp)):
            start = time.perf_counter()
            predicted = fit(train, val, test)
            rows.append(
                {
                    "model": f"{label} {data_type.value}",
                    "lags": layout.lags,
                    "seconds": time.perf_counter() - start,
                    **_scores(test.y, predicted, groups),
                }
            )
            tick()
    why = _recurrent_unavailable()
    for label, kind in (("RNN B", "rnn"), ("LSTM B", "lstm")):
        if why:
            rows.append({"model": label, "note": why})
            continue
        start = time.perf_counter()
        y_test, predicted = _recurrent(kind, history, catalog, train_rows, val_rows, test_rows)
        rows.append(
            {
                "model": label,
                "lags": SEQUENCE_TICKS,
                "seconds": time.perf_counter() - start,
                **_scores(y_test, predicted, groups),
            }
        )
        tick()

    assert linear_c is not None
    model, test = linear_c
    errors = test.y - model.predict(test.x)
    segments = np.concatenate([[0], np.cumsum(np.diff(test.rows) != 1)])
    study = compensation_study(errors, segments)
    best_s = 50 if 50 in study else max(study, key=lambda s: float(study[s].mean()))
    comp = study[best_s]
    compensated_scores = {}
    for label, idx in groups.items():
        compensated_scores[f"{label}_mse_reduction_pct"] = float(np.mean(comp[idx]))

    out.mkdir(parents=True, exist_ok=True)
    _plot_window_study(study, catalog, out / "window_study.png")
    zone1_label = _plot_zone1(history, catalog, model, test, out / "zone1_predicted_vs_actual.png")
    results = {
        "split": {
            "train_rows": int(train_rows.size),
            "validation_rows": int(val_rows.size),
            "test_rows": int(test_rows.size),
        },
        "source": source,
        "table": rows,
        "paper_kinds": {g: paper_kind(catalog, idx) for g, idx in groups.items()},
        "paper_table_temperature": {k: {"mse": v[0], "mape_pct": v[1]} for k, v in PAPER_TABLE_TEMPERATURE.items()},
        "compensation": {
            "window_sizes": list(study),
            "mse_reduction_pct": {str(s): [float(v) for v in study[s]] for s in study},
            "targets": list(catalog.targets),
            "at_s": best_s,
            **compensated_scores,
        },
        "zone1_plot_signal": zone1_label,
        "rbf_train_rows": min(RBF_TRAIN_ROWS, int(train_rows.size)),
        "machine": machine_info(),
    }
    write_results(out, results, _markdown(results, groups))
    return results


def _markdown(results: dict[str, Any], groups: dict[str, np.ndarray]) -> str:
    labels = list(groups)
    kinds = results["paper_kinds"]
    paper_group = next((g for g in labels if kinds[g] == "zone_temperature"), None)
    head = "| model | lags (RNN/LSTM: sequence length) | " + " | ".join(f"{g} MSE | {g} MAPE (%)" for g in labels)
    head += f" | paper {paper_group} MSE | paper MAPE (%) |" if paper_group else " |"
    lines = [
        f"# Prediction benchmark (paper Table 2) on {results['source']}",
        "",
        head,
        "|" + "---|" * (2 + 2 * len(labels) + (2 if paper_group else 0)),
    ]
    for row in results["table"]:
        if "note" in row:
            lines.append(f"| {row['model']} | | {row['note']} |")
            continue
        cells = " | ".join(f"{row[f'{g}_mse']:.4g} | {row[f'{g}_mape_pct']:.3f}" for g in labels)
        line = f"| {row['model']} | {row.get('lags', '')} | {cells} |"
        if paper_group:
            paper = results["paper_table_temperature"].get(row["model"], {})
            line += f" {paper.get('mse', '')} | {paper.get('mape_pct', '')} |"
        lines.append(line)
    comp = results["compensation"]
    paper_comp = [f"{g} {PAPER_COMPENSATION_PCT[kinds[g]]} %" for g in labels if kinds[g] in PAPER_COMPENSATION_PCT]
    lines += [
        "",
        f"Error compensation at S = {comp['at_s']}: "
        + ", ".join(f"{g} MSE reduced by {comp[f'{g}_mse_reduction_pct']:.2f} %" for g in labels)
        + (f" (paper: {', '.join(paper_comp)})." if paper_comp else "."),
        "",
        "Persistence and ridge are scored on the test rows of SVR (linear) C.",
        f"SVR (RBF) is fitted on at most the most recent {results['rbf_train_rows']} training rows (exact kernel SVR is O(n^2)).",
        "Split (history rows, before rows without a complete lag window or with bad data are left out): "
        + ", ".join(f"{k} {v}" for k, v in results["split"].items()),
        "",
    ]
    return "\n".join(lines)


def _baselines(
    history: PlantHistory,
    catalog: Catalog,
    ts: TrainingSet,
    train_rows: np.ndarray,
    test: TrainingSet,
    groups: dict[str, np.ndarray],
    lags: int,
) -> list[dict[str, Any]]:
    """Persistence (the targets at the frame before) and ridge on the same features, on ``test``."""
    from sklearn.linear_model import RidgeCV

    now = history.values[test.rows - 1][:, catalog.columns(catalog.targets)]
    train = _split(ts, train_rows)
    sx, sy = Standardiser.fit(train.x), Standardiser.fit(train.y)
    ridge = RidgeCV(alphas=RIDGE_ALPHAS).fit(sx.apply(train.x), sy.apply(train.y))
    predicted = ridge.predict(sx.apply(test.x)) * sy.scale + sy.mean
    return [
        {"model": "persistence", "lags": 0, **_scores(test.y, now, groups)},
        {"model": "ridge C", "lags": lags, **_scores(test.y, predicted, groups)},
    ]


def _plot_window_study(study: dict[int, np.ndarray], catalog: Catalog, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = list(study)
    values = np.array([study[s] for s in sizes])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, name in enumerate(catalog.targets):
        ax.plot(sizes, values[:, k], marker="o", ms=3, label=name)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xscale("log")
    ax.set_xlabel("window size S (ticks)")
    ax.set_ylabel("MSE reduction (%)")
    ax.set_title("Error compensation: MSE reduction against window size (test split)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _plot_zone1(history: PlantHistory, catalog: Catalog, model: Any, test: TrainingSet, out: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = catalog.targets[0]
    k = 0
    days = (history.stamps_ns[test.rows] - history.stamps_ns[test.rows[0]]) / 86_400e9
    fig, ax = plt.subplots(figsize=(12, 4))
    ax.plot(days, test.y[:, k], lw=0.7, label="actual")
    ax.plot(days, model.predict(test.x)[:, k], lw=0.7, label="predicted (SVR linear, type C)")
    ax.set_xlabel("days into the test split")
    ax.set_ylabel(catalog.signal(name).unit)
    ax.set_title(f"{name}: actual and predicted")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return name
