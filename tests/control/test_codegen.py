"""The compiled linearization equals the CasADi VM and the model's own Jacobians."""

import numpy as np

from common.model import NX
from uav_agent.control.codegen import IW_VX, IW_XC, NW_STAGE, Linearization, cache_dir, get_linearization


def test_compiled_matches_vm_and_is_cached(params, model, tmp_path, monkeypatch):
    lin = get_linearization(params, 0.1, 20)
    assert lin.compiled
    assert any(cache_dir().glob("copa_lin_h20_*.so"))
    vm = Linearization(params, 0.1, 20, codegen=False)
    assert not vm.compiled
    rng = np.random.default_rng(1)
    w = rng.normal(0, 0.3, (20, NW_STAGE))
    w[:, 2] += 2.0
    w[:, 6] += 1.0
    w[:, 13] += 9.81
    w[:, IW_XC:IW_VX] = w[:, :NX]
    w[:, IW_VX] = 4.0
    lin.inputs()[:] = w
    vm.inputs()[:] = w
    a, b = lin.evaluate().copy(), vm.evaluate()
    assert np.allclose(a, b, rtol=1e-10, atol=1e-10)
    L = lin.layout
    xn, A, B = (np.asarray(v) for v in model.F_jac(w[3, :NX], w[3, NX:NX + 5], w[3, NX + 5:NX + 11]))
    A_rec = np.zeros((NX, NX))
    A_rec[L.A_rows, L.A_cols] = a[3, L.o_A]
    assert np.allclose(A_rec, A) and np.allclose(a[3, L.o_xnext], xn.ravel())
