"""Hot path 5: discrete geodesics through a decoder g (energy minimisation).

Decoders: common.reference_decoders() — marker decoder g: R^4 -> R^24 and
PointNet decoder g: R^64 -> R^1536 (torch.manual_seed(0) init, eval mode, weights
in fixtures/*_decoder.npz). Endpoints: gen = torch.Generator().manual_seed(2);
z_a = torch.rand(D, generator=gen); z_b = torch.rand(D, generator=gen).
Curve: z_0 = z_a, z_{N+1} = z_b, N interior points (N = 10, 50), initialised on the
straight line z_i = z_a + i/(N+1) (z_b - z_a).
Energy (the paper's): E = sum_{i=0..N} ||g(z_{i+1}) - g(z_i)||^2; length
L = sum ||g(z_{i+1}) - g(z_i)||; both reported for the result and for the straight line.

Workloads
  A "literal": minimise E with torch Adam lr 1e-3 or SGD lr 1e-2, stop when
    sum ||dE/dz_i||^2 < 1e-8 or after 2,000 iterations.
    With these random decoders the straight line already meets the tolerance
    (its squared gradient is ~1e-12), so this converges at the first evaluation; it is
    kept because it is what the paper specifies.
  B "fixed-2000": minimise E / E_line (scale-free), exactly 2,000 iterations, no early
    stop — a per-iteration cost anchor that another implementation can rerun
    step for step. Adam lr 1e-3 and plain gradient descent (SGD) lr 1e-2/(N+1)
    (the Hessian of E/E_line grows like N+1; lr 1e-2 diverges on the marker decoder).
  C stochman 0.3.0: stochman.geodesic.geodesic_minimizing_energy (its own solver:
    Adam lr 0.1, stop when max |grad| < 1e-4, max_iter=2000) on a DiscreteCurve with
    N+2 nodes and eval_grid = N+2 (energy evaluated at the nodes), with an
    EmbeddedManifold whose embed is g (workload A's energy, times stochman's
    dt = N+1) and, for the workload-B analogue, g / sqrt(E_line).
  E "evaluation": one bare forward + backward of the curve energy at the straight
    line (decode the N+2 codes, E, dE/dz of the N interior codes; the decoder's
    parameters need no gradient), float32 and float64 (a double copy of the
    decoder): the same work as one of lasesom's energy+gradient evaluations, no
    optimiser step. `flop` counts the multiply-adds of the Linear layers (2 per
    weight, forward for N+2 codes and the input gradient for N+2 rows).
Time to the same energy (scripts/bench-vs-peers): every workload-B row also gives
`iterations_to_final_energy`, the first iteration whose E/E_line is within 1e-8 of the
ratio the run ends with, and `s_to_final_energy` = median_s x that / iterations (the
run's own per-iteration cost), so a solver can be timed to the energy torch reached.
Env PEER_GEO_OPTS ("Adam", "SGD" or both, comma-separated; default both) and
PEER_GEO_DECODERS ("marker", "pointnet"; default both) select rows.
Each timing is the median of 5 solves from the straight line (plus one short warm-up).
Env: GEO_ITERS overrides the 2,000 (cap for A and C, fixed count for B) — only to
shrink the run on a busy box; the anchors use 2,000. ANCHOR_THREADS=1 for 1 thread.
"""
import copy
import sys
import time
import statistics

from common import bench, emit, reference_decoders, torch_setup

torch = torch_setup(0)
import os
ITERS = int(os.environ.get("GEO_ITERS", "2000"))  # smoke tests only; the anchor is 2000
from stochman.curves import DiscreteCurve
from stochman.geodesic import geodesic_minimizing_energy
from stochman.manifold import EmbeddedManifold


def endpoints(D):
    gen = torch.Generator().manual_seed(2)
    return torch.rand(D, generator=gen), torch.rand(D, generator=gen)


def energy_length(dec, Zfull):
    with torch.no_grad():
        Y = dec(Zfull).reshape(Zfull.shape[0], -1)
        d = Y[1:] - Y[:-1]
        return float((d ** 2).sum()), float(d.norm(dim=1).sum())


def straight(za, zb, N):
    t = torch.linspace(0, 1, N + 2)[:, None]
    return za + (zb - za) * t


def solve_torch(dec, za, zb, N, opt_name, lr, scale, max_iter, tol, early_stop):
    Zi = straight(za, zb, N)[1:-1].clone().requires_grad_(True)
    opt = torch.optim.Adam([Zi], lr=lr) if opt_name == "Adam" else torch.optim.SGD([Zi], lr=lr)
    first_below = None
    hist = []
    for k in range(max_iter):
        opt.zero_grad(set_to_none=True)
        Y = dec(torch.cat([za[None], Zi, zb[None]])).reshape(N + 2, -1)
        E = ((Y[1:] - Y[:-1]) ** 2).sum() * scale
        E.backward()
        hist.append(float(E))
        g2 = float((Zi.grad ** 2).sum())
        if g2 < tol and first_below is None:
            first_below = k + 1
            if early_stop:
                break
        opt.step()
    return {"iterations": k + 1, "grad_sq_sum_last": g2, "first_iter_grad_sq_below_tol": first_below,
            "Z": torch.cat([za[None], Zi.detach(), zb[None]]), "history": hist, "scale": scale}


class DecoderManifold(EmbeddedManifold):
    def __init__(self, dec, s=1.0):
        self.dec, self.s, self.calls = dec, s, 0

    def embed(self, points, jacobian=False):
        self.calls += 1
        shp = points.shape
        y = self.dec(points.reshape(-1, shp[-1])).reshape(*shp[:-1], -1)
        return y * self.s


def solve_stochman(dec, za, zb, N, s):
    M = DecoderManifold(dec, s)
    curve = DiscreteCurve(begin=za, end=zb, num_nodes=N + 2)
    ok = geodesic_minimizing_energy(curve, M, optimizer=torch.optim.Adam, max_iter=ITERS, eval_grid=N + 2)
    Z = torch.cat([za[None], curve.params.detach()[0], zb[None]])
    return {"iterations": M.calls, "converged_own_criterion": bool(ok), "Z": Z}


def record(name_case, method, st, out, dec, za, zb, N, extra=None):
    E_line, L_line = energy_length(dec, straight(za, zb, N))
    E, L = energy_length(dec, out["Z"])
    r = {"bench": "geodesic", "case": name_case, "method": method, **st,
         "iterations": out["iterations"], "s_per_iteration": st["median_s"] / out["iterations"],
         "energy_final": E, "energy_straight_line": E_line, "energy_ratio": E / E_line,
         "length_final": L, "length_straight_line": L_line, "length_ratio": L / L_line,
         "iteration_cap": ITERS}
    for k in ("grad_sq_sum_last", "first_iter_grad_sq_below_tol", "converged_own_criterion"):
        if k in out:
            r[k] = out[k]
    if "history" in out and out["scale"] != 1.0:
        # history holds E * scale = E / E_line (float32 forward) before each step;
        # the final ratio is after the last step
        target = E / E_line + 1e-8
        it = next((i for i, e in enumerate(out["history"]) if e <= target), out["iterations"])
        it = max(it, 1)
        r["iterations_to_final_energy"] = it
        r["s_to_final_energy"] = st["median_s"] * it / out["iterations"]
    r.update(extra or {})
    emit(r)


def linear_flop(dec, rows):
    """2 x weights x rows for the forward, the same for the input gradient."""
    w = sum(m.weight.numel() for m in dec.modules() if isinstance(m, torch.nn.Linear))
    return 4.0 * w * rows


def bare_evaluation(dec, za, zb, N, dtype, reps):
    """Median time of one forward + backward of E at the straight line (reps per timing)."""
    d = copy.deepcopy(dec).to(dtype)
    za, zb = za.to(dtype), zb.to(dtype)
    Zi = straight(za, zb, N)[1:-1].clone().requires_grad_(True)

    def run():
        for _ in range(reps):
            Zi.grad = None
            Y = d(torch.cat([za[None], Zi, zb[None]])).reshape(N + 2, -1)
            ((Y[1:] - Y[:-1]) ** 2).sum().backward()
        return float(Zi.grad.abs().sum())

    st, check = bench(run, repeats=7, warmup=1)
    for k, v in st.items():
        if k.endswith("_s"):
            st[k] = [x / reps for x in v] if isinstance(v, list) else v / reps
    return st, check


def main():
    mdec, pdec = reference_decoders()
    only = set((sys.argv[1] if len(sys.argv) > 1 else "all").split(","))
    decs = [("marker 4->24", mdec, 4), ("PointNet 64->1536", pdec, 64)]
    want_decs = os.environ.get("PEER_GEO_DECODERS", "marker,pointnet").lower().split(",")
    decs = [d for d in decs if d[0].split()[0].lower() in want_decs]
    want_opts = os.environ.get("PEER_GEO_OPTS", "Adam,SGD").split(",")
    for dname, dec, D in decs:
        za, zb = endpoints(D)
        for N in (10, 50):
            case = f"{dname}, N={N} interior"
            E_line, _ = energy_length(dec, straight(za, zb, N))
            if only & {"all", "E"}:
                reps = 200 if D == 4 else 5
                for prec, dtype in (("f32", torch.float32), ("f64", torch.float64)):
                    st, check = bare_evaluation(dec, za, zb, N, dtype, reps)
                    emit({"bench": "geodesic", "case": case, "precision": prec,
                          "method": "E bare forward+backward of the curve energy", **st,
                          "evaluations_per_timing": reps, "gradient_abs_sum": check,
                          "flop": linear_flop(dec, N + 2)})
            if only & {"all", "A"}:
                for opt_name, lr in (("Adam", 1e-3), ("SGD", 1e-2)):
                    st, out = bench(lambda: solve_torch(dec, za, zb, N, opt_name, lr, 1.0, ITERS, 1e-8, True),
                                    repeats=5)
                    record(case, f"A literal: torch {opt_name} lr={lr:.3g}, tol sum grad^2<1e-8, cap {ITERS}", st, out, dec, za, zb, N)
            if only & {"all", "B"}:
                for opt_name, lr in (("Adam", 1e-3), ("SGD", 1e-2 / (N + 1))):
                    if opt_name not in want_opts:
                        continue
                    solve_torch(dec, za, zb, N, opt_name, lr, 1 / E_line, 20, 0, False)  # warm-up
                    st, out = bench(lambda: solve_torch(dec, za, zb, N, opt_name, lr, 1 / E_line, ITERS, 1e-8, False),
                                    repeats=5, warmup=0)
                    record(case, f"B fixed-{ITERS}: torch {opt_name} lr={lr:.3g} on E/E_line", st, out, dec, za, zb, N)
            if only & {"all", "C"}:
                for label, s in (("E (A analogue)", 1.0), ("E/E_line (B analogue)", E_line ** -0.5)):
                    st, out = bench(lambda: solve_stochman(dec, za, zb, N, s), repeats=5)
                    record(case, f"C stochman geodesic_minimizing_energy on {label}, max_iter {ITERS}", st, out, dec, za, zb, N)


if __name__ == "__main__":
    main()
