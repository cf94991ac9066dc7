"""An exported policy (`egtqc export onnx`) checked by onnx and run by onnxruntime against
the numbers egtqc itself computed for the same observations (onnx/tests/onnxruntime.rs).

Usage: python check.py MODEL.onnx DATA_DIR [--tolerance 1e-5]

DATA_DIR holds .npy files:
    observations.npy  float32 [rows, observation_dim]: raw policy inputs (observation, then
                      desired goal);
    actions.npy       float64 [rows, action_dim]: egtqc's deterministic actions for them in
                      the task's units (Learner::act, then EnvSpec::scale_action);
    return_atoms.npy  float32 [rows, kept] (only for a model exported with --with-critic):
                      egtqc's truncated return distribution (Inference::return_atoms).

Steps: onnx.checker.check_model(full_check=True) (the schema checks plus strict shape
inference), then one onnxruntime session (CPU, default optimizations, as a deployment would
run it) on all rows as one batch, and on the first rows one at a time (the batch dimension is
dynamic).

An output passes when every value is within the tolerance of egtqc's, absolutely for values
up to 1 in magnitude and relatively above: |onnx - egtqc| <= tolerance * max(1, |egtqc|)
("max_scaled_diff"). float32 keeps about 7 significant digits, so a return atom of 70 is only
known to +-4e-6 per rounding, and two float32 implementations that sum 256 products in
different orders (egtqc's gemm kernels, onnxruntime's MLAS) cannot agree to 1e-5 absolutely
there; for actions in [-1, 1] the two measures coincide. "max_abs_diff" is reported too.

Prints one JSON line:
    {"pass": bool, "checker": "ok" | message, "rows": n, "tolerance": t,
     "max_abs_diff": {"action": d, "return_atoms": d},
     "max_scaled_diff": {"action": d, "return_atoms": d}, "single_row_max_abs_diff": d,
     "inputs": {name: shape}, "outputs": {name: shape}, "opset": [...], "ir_version": v,
     "metadata": {key: value}, "versions": {...}, "problems": [...]}
and exits 0 when pass is true, 1 otherwise.
"""

import argparse
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort

SINGLE_ROWS = 16


def shape_of(value_info):
    dims = value_info.type.tensor_type.shape.dim
    return [d.dim_param if d.HasField("dim_param") else d.dim_value for d in dims]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("model")
    parser.add_argument("data")
    parser.add_argument("--tolerance", type=float, default=1e-5)
    args = parser.parse_args()

    problems = []
    model = onnx.load(args.model)
    try:
        onnx.checker.check_model(model, full_check=True)
        checker = "ok"
    except Exception as e:  # noqa: BLE001 - any checker failure is reported, not raised
        checker = str(e)
        problems.append("onnx.checker: " + checker)

    observations = np.load(os.path.join(args.data, "observations.npy"))
    expected = {"action": np.load(os.path.join(args.data, "actions.npy"))}
    atoms_path = os.path.join(args.data, "return_atoms.npy")
    if os.path.exists(atoms_path):
        expected["return_atoms"] = np.load(atoms_path)
    if observations.dtype != np.float32:
        problems.append(f"observations are {observations.dtype}, not float32")

    session = ort.InferenceSession(args.model, providers=["CPUExecutionProvider"])
    inputs = [i.name for i in session.get_inputs()]
    outputs = [o.name for o in session.get_outputs()]
    if inputs != ["observation"]:
        problems.append(f"inputs are {inputs}, not ['observation']")
    if sorted(outputs) != sorted(expected):
        problems.append(f"outputs are {outputs}, the reference has {sorted(expected)}")

    got = dict(zip(outputs, session.run(outputs, {"observation": observations})))
    diffs, scaled = {}, {}
    for name, want in expected.items():
        if name not in got:
            continue
        have = got[name]
        if have.dtype != np.float32:
            problems.append(f"{name} is {have.dtype}, not float32")
        if have.shape != want.shape:
            problems.append(f"{name} has shape {list(have.shape)}, expected {list(want.shape)}")
            continue
        want = want.astype(np.float64)
        delta = np.abs(have.astype(np.float64) - want)
        diffs[name] = float(np.max(delta))
        scaled[name] = float(np.max(delta / np.maximum(1.0, np.abs(want))))
        if not np.all(np.isfinite(have)):
            problems.append(f"{name} holds non-finite values")
        if not scaled[name] <= args.tolerance:
            problems.append(
                f"{name} differs by {diffs[name]:.3g} ({scaled[name]:.3g} of max(1, |value|)) "
                f"> {args.tolerance:g}"
            )

    single = 0.0
    for r in range(min(SINGLE_ROWS, len(observations))):
        one = session.run(outputs, {"observation": observations[r : r + 1]})
        for name, value in zip(outputs, one):
            if name in got:
                single = max(single, float(np.max(np.abs(value - got[name][r : r + 1]))))
    if not single <= args.tolerance:
        problems.append(f"single-row runs differ from the batch by {single:.3g}")

    report = {
        "pass": not problems,
        "checker": checker,
        "rows": int(len(observations)),
        "tolerance": args.tolerance,
        "max_abs_diff": diffs,
        "max_scaled_diff": scaled,
        "single_row_max_abs_diff": single,
        "inputs": {v.name: shape_of(v) for v in model.graph.input},
        "outputs": {v.name: shape_of(v) for v in model.graph.output},
        "opset": [{"domain": o.domain, "version": o.version} for o in model.opset_import],
        "ir_version": model.ir_version,
        "metadata": {p.key: p.value for p in model.metadata_props},
        "versions": {
            "onnx": onnx.__version__,
            "onnxruntime": ort.__version__,
            "numpy": np.__version__,
        },
        "problems": problems,
    }
    print(json.dumps(report))
    return 0 if report["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
