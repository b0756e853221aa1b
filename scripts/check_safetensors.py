"""Load a lasesom-models checkpoint into the equivalent PyTorch modules and check
that the decoder reproduces the checkpoint's own decoder output.

Usage: python scripts/check_safetensors.py CHECKPOINT_DIR [--tol 1e-5] [--numpy]

Needs numpy, torch and safetensors (`pip install numpy torch safetensors`). Without
torch (or with --numpy) it falls back to a numpy-only check: it reads the file
with `safetensors.numpy` (or, without that package, parses it itself: 8-byte
little-endian header length, JSON header, raw little-endian tensors) and
evaluates the same layers with numpy, so the exported file is still verified end
to end, just not through torch.nn modules. The tests run this path
(`scripts/test` installs numpy and safetensors, not torch).
Reads, from the checkpoint folder written by `lasesom-train` / `lasesom_models::train`:

* model.json          the architecture (kind marker-ae or pointnet-ae, layer widths,
                      batch norm flags, activations) and the input dimension;
* weights.safetensors the weights under burn's names and layouts:
                      `<stack>.<i>.linear.weight` is [in, out] (PyTorch wants [out, in]),
                      `<stack>.<i>.linear.bias`, and for batch-norm layers
                      `<stack>.<i>.norm.{gamma,beta,running_mean,running_var}`
                      (PyTorch: weight, bias, running_mean, running_var);
                      stacks: `encoder` / `decoder` (marker AE), `point_layers` /
                      `decoder` (PointNet AE; the per-point layers are 1x1 Conv1d in
                      PyTorch, as in the paper's Table II);
* check_codes.npy     up to 16 latent codes (float64);
* decoded.npy         the decoder network's output for them (normalised feature
                      space, i.e. before de-normalisation to metres), float64.

It builds nn.Sequential modules in eval mode (BatchNorm uses the running statistics),
runs the decoder on check_codes.npy in float64 and prints the maximum absolute
difference to decoded.npy; exits 1 if it exceeds --tol (burn trained in float32,
both sides evaluate the same float32 weights in float64, so the difference is
~1e-12; the tolerance leaves room for a float32 evaluation).
"""
import json
import sys
from pathlib import Path

import numpy as np

try:
    import torch
    import torch.nn as nn
    from safetensors.torch import load_file

    ACT = {"relu": nn.ReLU, "sigmoid": nn.Sigmoid, "tanh": nn.Tanh, "identity": nn.Identity}
except ImportError:  # numpy-only fallback below
    torch = None
BN_EPS = 1e-5  # burn's BatchNormConfig default, same as PyTorch's

ST_DTYPES = {"F32": "<f4", "F64": "<f8", "F16": "<f2", "I64": "<i8", "I32": "<i4"}
NP_ACT = {
    "relu": lambda x: np.maximum(x, 0.0),
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-x)),
    "tanh": np.tanh,
    "identity": lambda x: x,
}


def load_safetensors_numpy(path):
    """Read a .safetensors file into {name: float64 array}: through the
    `safetensors` package (its numpy loader) when installed, else by parsing
    the file with numpy only. Returns (arrays, reader name)."""
    try:
        from safetensors.numpy import load_file as st_load
    except ImportError:
        return parse_safetensors_numpy(path), "numpy"
    try:
        return {k: v.astype(np.float64) for k, v in st_load(str(path)).items()}, "numpy+safetensors"
    except Exception as e:  # the library's own message, with the file named
        raise SystemExit(f"{path}: safetensors cannot read it: {e}")


def parse_safetensors_numpy(path):
    """Parse a .safetensors file with numpy only: {name: float64 array}."""
    raw = Path(path).read_bytes()
    if len(raw) < 8:
        raise SystemExit(f"{path}: {len(raw)} bytes, too short for a safetensors header")
    n = int.from_bytes(raw[:8], "little")
    if 8 + n > len(raw):
        raise SystemExit(f"{path}: header length {n} runs past the end of the file ({len(raw)} bytes)")
    header = json.loads(raw[8:8 + n])
    body = raw[8 + n:]
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        lo, hi = info["data_offsets"]
        if info["dtype"] not in ST_DTYPES:
            raise SystemExit(f"{path}: tensor {name} has dtype {info['dtype']}, not handled")
        a = np.frombuffer(body[lo:hi], dtype=ST_DTYPES[info["dtype"]]).reshape(info["shape"])
        out[name] = a.astype(np.float64)
    return out


def stack_numpy(sd, prefix, inp, specs):
    """The same layers as `stack`, as a list of numpy functions (eval mode)."""
    fns, width = [], inp
    for i, s in enumerate(specs):
        w = sd[f"{prefix}.{i}.linear.weight"]  # [in, out]: y = x @ w + b
        if tuple(w.shape) != (width, s["width"]):
            raise SystemExit(f"{prefix}.{i}.linear.weight has shape {tuple(w.shape)}, model.json implies {(width, s['width'])}")
        b = sd.get(f"{prefix}.{i}.linear.bias", np.zeros(s["width"]))
        bn = None
        if s["batch_norm"]:
            bn = tuple(sd[f"{prefix}.{i}.norm.{k}"] for k in ("gamma", "beta", "running_mean", "running_var"))
        fns.append((w, b, bn, NP_ACT[s["activation"]]))
        width = s["width"]

    def run(x):
        for w, b, bn, act in fns:
            x = x @ w + b
            if bn is not None:
                g, be, m, v = bn
                x = (x - m) / np.sqrt(v + BN_EPS) * g + be
            x = act(x)
        return x

    return run, width


def stack(sd, prefix, inp, specs, conv=False):
    """nn.Sequential of Linear (or 1x1 Conv1d) [+ BatchNorm1d] + activation per spec."""
    layers, width = [], inp
    for i, s in enumerate(specs):
        w = sd[f"{prefix}.{i}.linear.weight"]  # burn layout [in, out]
        b = sd.get(f"{prefix}.{i}.linear.bias")
        if tuple(w.shape) != (width, s["width"]):
            raise SystemExit(f"{prefix}.{i}.linear.weight has shape {tuple(w.shape)}, model.json implies {(width, s['width'])}")
        if conv:
            lin = nn.Conv1d(width, s["width"], 1)
            lin.weight.data = w.T.contiguous().unsqueeze(-1).clone()
        else:
            lin = nn.Linear(width, s["width"])
            lin.weight.data = w.T.contiguous().clone()
        lin.bias.data = b.clone() if b is not None else torch.zeros(s["width"])
        layers.append(lin)
        if s["batch_norm"]:
            bn = nn.BatchNorm1d(s["width"], eps=BN_EPS)
            bn.weight.data = sd[f"{prefix}.{i}.norm.gamma"].clone()
            bn.bias.data = sd[f"{prefix}.{i}.norm.beta"].clone()
            bn.running_mean.data = sd[f"{prefix}.{i}.norm.running_mean"].clone()
            bn.running_var.data = sd[f"{prefix}.{i}.norm.running_var"].clone()
            layers.append(bn)
        layers.append(ACT[s["activation"]]())
        width = s["width"]
    return nn.Sequential(*layers), width


def main():
    args = sys.argv[1:]
    if not args:
        raise SystemExit(__doc__)
    ckpt = Path(args[0])
    tol = float(args[args.index("--tol") + 1]) if "--tol" in args else 1e-5
    meta = json.loads((ckpt / "model.json").read_text())
    arch = meta["architecture"]
    d = meta["input_dim"]
    out_spec = {"width": d, "batch_norm": arch["output_batch_norm"], "activation": arch["output_activation"]}
    if torch is None or "--numpy" in args:
        return check_numpy(ckpt, meta, arch, d, out_spec, tol)
    sd = load_file(str(ckpt / "weights.safetensors"))
    if arch["kind"] == "marker-ae":
        enc, k = stack(sd, "encoder", d, arch["encoder"])
    elif arch["kind"] == "pointnet-ae":
        enc, k = stack(sd, "point_layers", 3, arch["point_layers"], conv=True)  # on [B, 3, N], then max over N
    else:
        raise SystemExit(f"{ckpt / 'model.json'}: kind {arch['kind']!r} has no network weights (PCA)")
    dec, _ = stack(sd, "decoder", k, arch["decoder_hidden"] + [out_spec])
    if k != meta["latent_dim"]:
        raise SystemExit(f"latent width {k} disagrees with model.json latent_dim {meta['latent_dim']}")
    enc.eval().double()
    dec.eval().double()
    z = torch.from_numpy(np.load(ckpt / "check_codes.npy")).double()
    want = np.load(ckpt / "decoded.npy")
    with torch.no_grad():
        got = dec(z).numpy()
    err = float(np.abs(got - want).max())
    print(json.dumps({"checkpoint": str(ckpt), "kind": arch["kind"], "via": "torch", "codes": int(z.shape[0]),
                      "output_dim": int(got.shape[1]), "max_abs_diff": err, "tol": tol, "ok": err <= tol}))
    sys.exit(0 if err <= tol else 1)


def check_numpy(ckpt, meta, arch, d, out_spec, tol):
    sd, via = load_safetensors_numpy(ckpt / "weights.safetensors")
    if arch["kind"] == "marker-ae":
        _, k = stack_numpy(sd, "encoder", d, arch["encoder"])
    elif arch["kind"] == "pointnet-ae":
        _, k = stack_numpy(sd, "point_layers", 3, arch["point_layers"])
    else:
        raise SystemExit(f"{ckpt / 'model.json'}: kind {arch['kind']!r} has no network weights (PCA)")
    if k != meta["latent_dim"]:
        raise SystemExit(f"latent width {k} disagrees with model.json latent_dim {meta['latent_dim']}")
    dec, _ = stack_numpy(sd, "decoder", k, arch["decoder_hidden"] + [out_spec])
    z = np.load(ckpt / "check_codes.npy").astype(np.float64)
    want = np.load(ckpt / "decoded.npy")
    got = dec(z)
    err = float(np.abs(got - want).max())
    print(json.dumps({"checkpoint": str(ckpt), "kind": arch["kind"], "via": via, "codes": int(z.shape[0]),
                      "output_dim": int(got.shape[1]), "max_abs_diff": err, "tol": tol, "ok": err <= tol}))
    sys.exit(0 if err <= tol else 1)


if __name__ == "__main__":
    main()
