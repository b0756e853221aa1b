"""Hot path 4: full Jacobian of the PointNet AE decoder g: R^64 -> R^1536.

Decoder: common.reference_decoders() (torch.manual_seed(0) init, eval mode,
weights in fixtures/pointnet_decoder.npz). Inputs: z0 = torch.rand(64) and
Z = torch.rand(32, 64) from torch.Generator().manual_seed(1) (z0 first, then Z).
Methods:
  * torch.autograd.functional.jacobian(f, z0)                       (1536 reverse passes)
  * ... vectorize=True                                              (one vmapped reverse)
  * ... vectorize=True, strategy="forward-mode"                     (64 vmapped JVPs)
  * torch.func.jacrev(f)(z0), torch.func.jacfwd(f)(z0)
  * batch of 32: torch.func.vmap(torch.func.jacrev(f))(Z), vmap(jacfwd(f))(Z)
  * closed-form chain rule (diag(sigma') W products, batched einsum) as the
    "no autodiff overhead" reference
All results are checked against the closed form (max abs diff).
--lean (scripts/bench-vs-peers): only the batch-of-32 rows (float32, and
vmap(jacfwd) on a float64 copy of the decoder for the f64 comparison).
Fixture: fixtures/jacobian_fixture.npz with z0, J0 [1536,64], Z [32,64], JZ_first2 [2,1536,64]
(float32, closed-form values).
"""
import copy
import sys

import numpy as np

from common import FIXTURES, bench, emit, reference_decoders, torch_setup

torch = torch_setup(0)
from torch.func import jacfwd, jacrev, vmap


def main():
    _, dec = reference_decoders()
    gen = torch.Generator().manual_seed(1)
    z0 = torch.rand(64, generator=gen)
    Z = torch.rand(32, 64, generator=gen)

    def f(z):
        return dec(z.unsqueeze(0)).reshape(-1)

    # closed form: layers Linear -> BN(eval) -> sigmoid, Linear -> BN -> sigmoid, Linear -> sigmoid
    L1, B1, L2, B2, L3 = dec.net[0], dec.net[1], dec.net[3], dec.net[4], dec.net[6]

    def bn_scale(bn):
        return bn.weight / torch.sqrt(bn.running_var + bn.eps)

    def jac_closed(Zb):  # [B,64] -> [B,1536,64]
        with torch.no_grad():
            h1 = torch.sigmoid(B1(L1(Zb)))
            h2 = torch.sigmoid(B2(L2(h1)))
            y = torch.sigmoid(L3(h2))
            d1 = (h1 * (1 - h1)) * bn_scale(B1)  # [B,256]
            d2 = (h2 * (1 - h2)) * bn_scale(B2)  # [B,512]
            d3 = y * (1 - y)  # [B,1536]
            A1 = d1[:, :, None] * L1.weight[None]  # [B,256,64]
            A2 = d2[:, :, None] * torch.matmul(L2.weight, A1)  # [B,512,64]
            return d3[:, :, None] * torch.matmul(L3.weight, A2)  # [B,1536,64]

    J0_ref = jac_closed(z0[None])[0]
    JZ_ref = jac_closed(Z)

    single = {
        "autograd.functional.jacobian": (lambda: torch.autograd.functional.jacobian(f, z0), 5),
        "autograd.functional.jacobian vectorize=True": (
            lambda: torch.autograd.functional.jacobian(f, z0, vectorize=True), 11),
        "autograd.functional.jacobian vectorize=True forward-mode": (
            lambda: torch.autograd.functional.jacobian(f, z0, vectorize=True, strategy="forward-mode"), 11),
        "torch.func.jacrev": (lambda: jacrev(f)(z0), 11),
        "torch.func.jacfwd": (lambda: jacfwd(f)(z0), 11),
        "closed-form chain rule (batch 1)": (lambda: jac_closed(z0[None])[0], 21),
    }
    for name, (fn, reps) in ({} if "--lean" in sys.argv else single).items():
        st, J = bench(fn, repeats=reps)
        emit({"bench": "jacobian", "case": "PointNet decoder 64->1536, one z", "method": name, **st,
              "shape": list(J.shape), "max_abs_diff_vs_closed_form": float((J - J0_ref).abs().max())})

    batched = {
        "torch.func.vmap(jacrev)": lambda: vmap(jacrev(f))(Z),
        "torch.func.vmap(jacfwd)": lambda: vmap(jacfwd(f))(Z),
        "closed-form chain rule (batched einsum)": lambda: jac_closed(Z),
    }
    for name, fn in batched.items():
        st, J = bench(fn, repeats=11)
        emit({"bench": "jacobian", "case": "PointNet decoder 64->1536, batch of 32 z", "method": name, **st,
              "precision": "f32", "shape": list(J.shape),
              "max_abs_diff_vs_closed_form": float((J - JZ_ref).abs().max())})

    # the same batch in float64 (lasesom's f64 rows): a double copy of the decoder
    dec64 = copy.deepcopy(dec).double()
    Z64 = Z.double()

    def f64(z):
        return dec64(z.unsqueeze(0)).reshape(-1)

    st, J = bench(lambda: vmap(jacfwd(f64))(Z64), repeats=11)
    emit({"bench": "jacobian", "case": "PointNet decoder 64->1536, batch of 32 z", "method": "torch.func.vmap(jacfwd)",
          **st, "precision": "f64", "shape": list(J.shape),
          "max_abs_diff_vs_closed_form": float((J.float() - JZ_ref).abs().max())})

    # full JZ is 12.6 MB; keep the first two to stay under 5 MB
    np.savez(FIXTURES / "jacobian_fixture.npz", z0=z0.numpy(), J0=J0_ref.numpy(), Z=Z.numpy(),
             JZ_first2=JZ_ref[:2].numpy())


if __name__ == "__main__":
    main()
