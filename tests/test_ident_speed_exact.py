"""The speed paths compute the same numbers as the plain forms they replace."""

from __future__ import annotations

import numpy as np
import pytest

from identification import fit, models, tuning
from identification.models import Model


def test_scalar_zoh_matches_the_vectorised_form(monkeypatch):
    rng = np.random.default_rng(4)
    for trial in range(200):
        n = 1 + trial % 2
        h = 10 ** rng.uniform(-2, 0)
        a = 10 ** rng.uniform(-4, 1.5, (3, n))
        a[0, -1] = 0.0  # an integrator
        if n == 2:
            a[1, 0] = 2 * np.sqrt(a[1, 1])  # a double pole
        L = np.array([0.0, 3 * h, rng.uniform(0, 20) * h])
        monkeypatch.setattr(models, "SCALAR_BATCH", 0)
        ref = models.zoh_batch(a, L, h)
        monkeypatch.setattr(models, "SCALAR_BATCH", 16)
        got = models.zoh_batch(a, L, h)
        np.testing.assert_array_equal(got[2], ref[2])
        for g, r in zip(got[:2], ref[:2], strict=True):
            np.testing.assert_allclose(g, r, rtol=1e-12, atol=1e-14 * np.max(np.abs(r)))


def _exhaustive_best_ki(m: Model, Ks: np.ndarray, tds: list[float]):
    """The whole (T_d, K, w) grid, the first maximum in grid order (the plain search)."""
    w = tuning._wgrid(m)
    P = m.freqresp(w)
    beta = P / (1j * w)
    best = None
    for Td in tds:
        deriv = Td * 1j * w / (1 + 1j * w * Td / tuning.N_FILTER) if Td > 0 else 0.0
        Q = (1 + deriv) * P
        raw = tuning._raw_ki(Ks[:, None], np.abs(Q) ** 2, Q.real, (Q * np.conj(beta)).real,
                             beta.real, np.abs(beta) ** 2)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            ok = np.isfinite(raw) & (raw > 0) & (Ks / np.maximum(raw, 1e-300) >= 4 * Td)
        ki = np.where(ok, raw, -1.0)
        j = int(np.argmax(ki))
        if ki[j] > 0 and (best is None or ki[j] > best[0]):
            best = (float(ki[j]), float(Ks[j]), Td)
    return best


@pytest.mark.parametrize("m", [
    Model((1.0,), (1.0, 0.1), 2.0, "fotd"),
    Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd"),  # complex pair
    Model((0.5, 0.02), (1.0, 0.5, 0.02), 0.3, "soztd"),
    Model((1e-4,), (1.0, 0.02, 1e-4), 5.0, "sotd"),  # lag-dominated
])
def test_pruned_migo_search_finds_the_grid_maximum(m):
    w = tuning._wgrid(m)
    P = m.freqresp(w)
    up = tuning.ultimate_point(m)
    kmax = up[0] if up is not None else 10.0 / max(abs(P).min(), 1e-12)
    Ks = np.geomspace(1e-4 * kmax, kmax, 81)
    tds = list(np.linspace(0.0, 2.0 / up[1], 17)) if up is not None else [0.0]
    got = tuning._best_ki(P, w, P / (1j * w), Ks, tds)
    want = _exhaustive_best_ki(m, Ks, tds)
    assert (got is None) == (want is None)
    if want is not None:
        (ki, K, Ti), Td = got
        assert (ki, K, Td) == want and Ti == pytest.approx(K / ki)


def test_projection_matches_least_squares_on_the_regressors():
    rng = np.random.default_rng(2)
    t = np.arange(800) * 0.1
    u = np.where(np.sin(t / 3.0) > 0, 1.0, -2.0)
    y = 0.3 + np.convolve(u, np.exp(-np.arange(60) / 15.0) / 15.0)[: t.size]
    y = y + 0.01 * rng.standard_normal(t.size)
    for kind, a in (("fotd", [0.07]), ("sotd", [0.4, 0.05]), ("soztd", [0.4, 0.05])):
        for drift, x0 in ((False, False), (True, True)):
            proj = fit.Projection(kind, t, u, y, 0.1, drift=drift, initial_state=x0)
            X = proj.design(np.array(a), 0.35).copy()
            theta, r = proj.solve(np.array(a), 0.35)
            want, *_ = np.linalg.lstsq(X.T, y, rcond=None)
            np.testing.assert_allclose(theta, want, rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(r, y - want @ X, atol=1e-9)


def test_levenberg_marquardt_reaches_a_bounded_least_squares_optimum():
    tt = np.linspace(0.0, 4.0, 200)
    data = 2.0 * np.exp(-1.5 * tt) + 0.5

    def res(X: np.ndarray) -> np.ndarray:
        return X[:, :1] * np.exp(-X[:, 1:2] * tt) + X[:, 2:3] - data

    x, c = fit.levenberg_marquardt(res, np.array([1.0, 0.5, 0.0]), np.array([0.0, 0.0, -1.0]),
                                   np.array([10.0, 10.0, 0.4]), 200)
    # the offset's bound 0.4 is active: the others adjust to it
    assert x[2] == pytest.approx(0.4)
    assert c < float(np.sum(res(np.array([[2.0, 1.5, 0.4]]))[0] ** 2))


def test_plain_nelder_mead_takes_scipys_steps():
    from scipy.optimize import minimize

    from identification.reduce import nelder_mead

    def f(x) -> float:  # a nonsmooth max-type objective like the reduction's
        return max(abs(x[0] - 1.3) + 0.2 * abs(x[1]), (x[1] + 0.5) ** 2 + 0.1 * x[2] ** 2,
                   abs(x[2] - 0.7))

    for x0 in ([0.0, 0.0, 0.0], [2.0, -1.0, 3.0], [0.5, 0.0, -2.0]):
        want = minimize(f, np.array(x0), method="Nelder-Mead",
                        options={"xatol": 1e-6, "fatol": 1e-9, "maxiter": 600}).x
        assert nelder_mead(f, x0, 1e-6, 1e-9, 600) == list(want)


def test_migo_without_a_gain_range_is_none_not_an_error(monkeypatch):
    # an ultimate gain of 0 (|P| infinite at the crossover) gave np.geomspace(0, 0) a
    # ValueError inside identify (batch process 20, chirp_at=switch)
    m = Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd")
    monkeypatch.setattr(tuning, "ultimate_point", lambda _m: (0.0, 1.0))
    assert tuning.migo(m) is None and tuning.migo(m, pid=True) is None
    out = tuning.tune(m, with_migo=True)
    assert out["migo_pi"] is None and out["migo_pid"] is None


def _raw_ki_plain(K, qq, qr, q1, br, b2):
    """The k_i bound in its plain form, the reference for tuning._raw_ki."""
    c = (K * qq - 2.0 * tuning.CENTRE * qr) * K + (tuning.CENTRE**2 - tuning.RADIUS**2)
    ok0 = np.all(c >= 0, axis=-1)
    p = K * q1 - tuning.CENTRE * br
    disc = p * p - b2 * c
    with np.errstate(invalid="ignore"):
        root = np.where(disc > 0,
                        (-p - np.sqrt(np.maximum(disc, 0))) / np.maximum(b2, 1e-300), np.inf)
    root = np.where(root > 0, root, np.inf)
    return np.where(ok0, np.min(root, axis=-1), -1.0)


@pytest.mark.parametrize("m", [
    Model((1.0,), (1.0, 0.1), 2.0, "fotd"),
    Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd"),
    Model((0.5, 0.02), (1.0, 0.5, 0.02), 0.3, "soztd"),
    Model((1e-4,), (1.0, 0.02, 1e-4), 5.0, "sotd"),
    Model((2.0,), (1.0, 0.0), 0.5, "fotd"),  # an integrator
])
def test_raw_ki_equals_the_plain_form_bit_for_bit(m):
    w = tuning._wgrid(m)
    P = m.freqresp(w)
    beta = P / (1j * w)
    up = tuning.ultimate_point(m)
    kmax = up[0] if up is not None else 10.0 / max(abs(P).min(), 1e-12)
    Ks = np.geomspace(1e-4 * kmax, 3 * kmax, 97)
    for Td in (0.0, 0.3, 3.0):
        deriv = Td * 1j * w / (1 + 1j * w * Td / tuning.N_FILTER) if Td > 0 else 0.0
        Q = (1 + deriv) * P
        args = (np.abs(Q) ** 2, Q.real, (Q * np.conj(beta)).real, beta.real,
                np.abs(beta) ** 2)
        got = tuning._raw_ki(Ks[:, None], *args)
        want = _raw_ki_plain(Ks[:, None], *args)
        np.testing.assert_array_equal(got, want)
        assert np.any(got > 0) or np.all(want <= 0)


def _chordal_nugap_plain(m1: Model, m2: Model) -> tuple[float, float]:
    """metrics.chordal_nugap as first written: every grid point computed afresh."""
    from scipy.optimize import minimize_scalar

    from identification import metrics

    lo, hi = metrics.characteristic_frequencies(m1, m2)
    w = np.geomspace(lo, hi, 3000)
    k0 = metrics.chordal(m1.freqresp(w[:1] * 1e-6), m2.freqresp(w[:1] * 1e-6))[0]
    k = metrics.chordal(m1.freqresp(w), m2.freqresp(w))
    w = metrics._grid(m1, m2, 0.25 * max(k.max(), k0))
    k = metrics.chordal(m1.freqresp(w), m2.freqresp(w))
    best_k, best_w = float(k0), 0.0
    interior = np.flatnonzero((k[1:-1] >= k[:-2]) & (k[1:-1] >= k[2:])) + 1
    for i in interior[np.argsort(k[interior])[::-1][:8]]:
        def f(x, _m1=m1, _m2=m2):
            return -metrics.chordal(_m1.freqresp(x), _m2.freqresp(x))
        r = minimize_scalar(f, bounds=(w[i - 1], w[i + 1]), method="bounded",
                            options={"xatol": 1e-10 * w[i + 1]})
        if -r.fun > best_k:
            best_k, best_w = float(-r.fun), float(r.x)
    i = int(np.argmax(k))
    if k[i] > best_k:
        best_k, best_w = float(k[i]), float(w[i])
    return min(best_k, 1.0), best_w


@pytest.mark.parametrize("m1, m2", [
    (Model((1.0,), (1.0, 0.1), 2.0, "fotd"), Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd")),
    (Model((0.5, 0.02), (1.0, 0.5, 0.02), 0.3, "soztd"),
     Model((0.02,), (1.0, 0.5, 0.02), 0.3, "sotd")),  # equal delays: no ripple grid
    (Model((1e-4,), (1.0, 0.02, 1e-4), 5.0, "sotd"), Model((2.0,), (1.0, 0.0), 0.5, "fotd")),
    (Model((1.0,), (1.0, 1.0), 0.0, "fotd"), Model((1.0,), (1.0, 1.0), 40.0, "fotd")),
])
def test_chordal_nugap_matches_scalar_searches_on_the_whole_grid(m1, m2):
    """The log grid reused, the peaks refined together by zooming: the plain form's sup
    (every grid point afresh, scipy's bounded scalar search per peak) to rounding, never
    below it by more than that (each value is kappa at a frequency of the bracket)."""
    from identification import metrics

    k, w = metrics.chordal_nugap(m1, m2)
    k_plain, w_plain = _chordal_nugap_plain(m1, m2)
    assert k == pytest.approx(k_plain, rel=0, abs=1e-12)
    assert k >= k_plain - 1e-15
    assert w == pytest.approx(w_plain, rel=1e-6, abs=1e-12)


def test_refined_peak_is_the_bracket_maximum():
    """A bracket holding one smooth maximum: the zoom lands on it to far below the grid."""
    from identification import metrics

    m1 = Model((1.0,), (1.0, 0.1), 2.0, "fotd")
    m2 = Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd")
    w = np.geomspace(1e-3, 1e2, 200001)
    k = metrics.chordal(m1.freqresp(w), m2.freqresp(w))
    i = int(np.argmax(k))
    kz, wz = metrics.refine_peaks(m1, m2, np.array([w[i] * 0.98]), np.array([w[i] * 1.02]))
    assert kz[0] >= k[i] - 1e-15
    assert abs(wz[0] - w[i]) <= 2 * (w[i + 1] - w[i])


def _levenberg_marquardt_arrays(res, x0, lb, ub, max_eval, xtol=1e-8):
    """fit.levenberg_marquardt as first written, its small steps in numpy arrays."""
    m = x0.size
    x = np.clip(x0, lb, ub)
    r = res(x[None, :])[0]
    c = float(r @ r)
    if not np.isfinite(c):
        return x, float("inf")
    used, mu, eye = 1, -1.0, np.eye(m)
    while used < max_eval:
        dx = fit.FD_STEP * np.maximum(np.abs(x), 1.0)
        dx = np.where(x + dx > ub, -dx, dx)
        R = res(x[None, :] + eye * dx)
        used += m
        J = (R - r) / dx[:, None]
        H = fit._gram(J)
        hd = np.diag(H)
        if not np.all(np.isfinite(hd)):
            break
        g = J @ r
        tiny = 1e-14 * max(float(np.max(hd)), 1e-300)
        free = ~(((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0)))
        if not np.any(free):
            break
        if mu < 0:
            mu = 1e-3
        D = np.diag(hd[free] + tiny)
        Hf, gf = H[np.ix_(free, free)], g[free]
        accepted = False
        while used < max_eval and mu < 1e12:
            step = -np.linalg.solve(Hf + mu * D, gf)
            xn = x.copy()
            xn[free] += step
            xn = np.clip(xn, lb, ub)
            rn = res(xn[None, :])[0]
            used += 1
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn < c:
                accepted = True
                mu = max(mu / 3.0, 1e-9)
                break
            mu *= 4.0
        if not accepted:
            break
        moved = float(np.max(np.abs(xn - x) / np.maximum(np.abs(x), 1.0)))
        gain = (c - cn) / c if c > 0 else 0.0
        x, r, c = xn, rn, cn
        if gain < fit.FTOL or moved < xtol:
            break
    return x, c


@pytest.mark.parametrize("x0, lb, ub", [
    ([1.0, 0.5, 0.0], [0.0, 0.0, -1.0], [10.0, 10.0, 0.4]),  # the offset's bound active
    ([3.0, 4.0, 0.3], [0.0, 0.0, -1.0], [10.0, 10.0, 1.0]),  # interior optimum
    ([0.0, 0.1, 0.0], [0.0, 0.0, 0.0], [10.0, 1.2, 1.0]),  # starts on bounds
])
def test_levenberg_marquardt_in_plain_floats_takes_the_array_forms_steps(x0, lb, ub):
    tt = np.linspace(0.0, 4.0, 300)
    data = 2.0 * np.exp(-1.5 * tt) + 0.5 + 0.01 * np.sin(7 * tt)

    def res(X: np.ndarray) -> np.ndarray:
        return X[:, :1] * np.exp(-X[:, 1:2] * tt) + X[:, 2:3] - data

    args = (np.array(x0), np.array(lb), np.array(ub), 200)
    x, c = fit.levenberg_marquardt(res, *args)
    xw, cw = _levenberg_marquardt_arrays(res, *args)
    assert c == cw
    np.testing.assert_array_equal(x, xw)


def test_residuals_fast_paths_equal_the_masked_form(monkeypatch):
    rng = np.random.default_rng(5)
    t = np.arange(900) * 0.1
    u = np.where(np.sin(t / 4.0) > 0, 1.0, -2.0)
    y = 0.2 + np.convolve(u, np.exp(-np.arange(80) / 12.0) / 12.0)[: t.size]
    y = y + 0.01 * rng.standard_normal(t.size)
    sets = {"fotd": np.array([[0.08], [0.05], [np.nan]]),
            "sotd": np.array([[0.4, 0.05], [0.3, 0.02], [0.5, np.inf]]),
            "soztd": np.array([[0.4, 0.05], [0.3, 0.02], [0.2, 0.01]])}
    L = np.array([0.35, 1.2, 0.0])
    for kind, a in sets.items():
        for offset in (None, 0.2):
            proj = fit.Projection(kind, t, u, y, 0.1, offset=offset)
            got = proj.residuals(a, L)
            monkeypatch.setattr(fit, "SMALL_BATCH", 0)  # the masked path, as before
            want = proj.residuals(a, L)
            monkeypatch.setattr(fit, "SMALL_BATCH", 8)
            np.testing.assert_array_equal(got, want)
            for b in range(a.shape[0]):  # one set at a time (the fast path when finite)
                np.testing.assert_array_equal(proj.residuals(a[b:b + 1], L[b:b + 1])[0],
                                              want[b])
                if np.all(np.isfinite(a[b])):  # the plain path against design + project
                    np.testing.assert_array_equal(want[b], proj.solve(a[b], L[b])[1])


def test_sampled_chordal_distances_in_real_arithmetic_equal_the_complex_form():
    from identification import uncertainty

    rng = np.random.default_rng(7)
    for n, nb, nominal in ((1, 1, Model((0.5,), (1.0, 0.1), 2.0, "fotd")),
                           (1, 1, Model((0.002,), (1.0, 0.0), 60.0, "fotd")),  # integrating
                           (2, 1, Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd")),
                           (2, 2, Model((0.5, 0.02), (1.0, 0.5, 0.02), 0.3, "soztd"))):
        w = uncertainty._grid(nominal)
        P0 = nominal.freqresp(w)
        scale = np.abs(np.concatenate((nominal.den[1:], [nominal.delay], nominal.num)))
        draws = scale * (1 + 0.3 * rng.standard_normal((64, n + 1 + nb)))
        draws[0, :n] = 0.0  # an integrating draw
        draws[1, -1] = 1e300  # overflowing numerator: the plain form's answer
        a, L, b = np.maximum(draws[:, :n], 0.0), np.maximum(draws[:, n], 0.0), draws[:, n + 1:]
        want = uncertainty._sup_chordal_complex(n, nb, a, L, b, w, P0)
        got = np.maximum(uncertainty._sup_chordal_complex(n, nb, a, L, b, w[:1], P0[:1]),
                         uncertainty._sup_chordal_real(n, nb, a, L, b, w[1:], P0[1:]))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_model_caches_return_the_uncached_values_and_fresh_dicts():
    from identification import metrics, uncertainty

    m = Model((0.04,), (1.0, 0.3, 0.04), 1.0, "sotd")
    m2 = Model((1.0,), (1.0, 0.1), 2.0, "fotd")
    assert metrics.characteristic_frequencies(m, m2) == \
        metrics._characteristic_frequencies((m, m2))
    unhashable = Model([0.04], [1.0, 0.3, 0.04], 1.0, "sotd")  # type: ignore[arg-type]
    assert metrics.characteristic_frequencies(unhashable) == \
        metrics._characteristic_frequencies((m,))
    assert uncertainty.chordal_scale(m) == uncertainty._chordal_scale(m)
    assert uncertainty.chordal_scale(unhashable) == uncertainty._chordal_scale(m)
    first = tuning.fotd_equivalent(m)
    assert first == tuning._fotd_equivalent(m)
    first["Kp"] = -1.0  # a caller's change does not reach the cache
    assert tuning.fotd_equivalent(m) == tuning._fotd_equivalent(m)
    assert tuning.fotd_equivalent(unhashable) == tuning._fotd_equivalent(m)


def test_reduction_equals_the_two_row_chordal_distance_under_scipys_nelder_mead():
    """reduce_to_fotd against the reduction as first written: kappa^2 from separate real and
    imaginary rows, scipy's Nelder-Mead (whose steps the plain one takes, test above)."""
    import math

    from scipy.optimize import minimize

    from identification import reduce
    from identification.metrics import characteristic_frequencies

    best = Model((2.5e-5,), (1.0, 0.0099, 2.47e-5), 0.7, "sotd")
    starts = [(1.1, 467.0, 62.6), (1.0, 400.0, 30.0), (0.9, 300.0, 50.0)]
    t_max = 5e5
    lo, hi = characteristic_frequencies(best)
    w = np.geomspace(lo, hi, reduce.GRID)
    P = best.freqresp(w)
    Pr, Pi = P.real, P.imag
    Prw, Piw, w2 = Pr * w, Pi * w, w * w
    inv = 1.0 / (1 + Pr * Pr + Pi * Pi)
    k_lo, k_hi = np.log(0.9) - np.log(1e6), np.log(1.1) + np.log(1e6)

    def kappa2(x):
        K = math.exp(min(max(float(x[0]), k_lo), k_hi))
        T = math.exp(min(float(x[1]), np.log(t_max)))
        L = math.exp(min(float(x[2]), np.log(t_max)))
        dr = K * np.cos(w * L) - Pr + Piw * T
        di = K * np.sin(w * L) + Pi + Prw * T
        return (dr * dr + di * di) / (w2 * (T * T) + (1.0 + K * K)) * inv

    def soft(x):
        k2 = kappa2(x)
        m2 = float(k2.max())
        r = k2 / m2  # (kappa / m)^2, squared three times: ^16
        r = r * r
        r = r * r
        r = r * r
        return math.sqrt(m2) * (float(r.sum()) / reduce.GRID) ** (1 / 16)

    def hard(x):
        return math.sqrt(float(kappa2(x).max()))

    x = min((np.log([K, T, L]) for K, T, L in starts), key=hard)
    v = hard(x)
    for f in (soft, hard):
        xn = minimize(f, x, method="Nelder-Mead",
                      options={"xatol": reduce.XATOL, "fatol": reduce.FATOL,
                               "maxiter": reduce.MAX_ITER}).x
        if hard(xn) < v:
            x, v = xn, hard(xn)
    model, dist = reduce.reduce_to_fotd(best, starts, t_max)
    assert dist == v
    assert model.delay == math.exp(min(float(x[2]), np.log(t_max)))


def test_filter_continued_from_its_state_is_the_whole_record_filtered():
    rng = np.random.default_rng(8)
    x = np.cumsum(rng.standard_normal(3000))
    for b, a in ((np.array([0.0, 0.1, 0.05]), np.array([1.0, -0.99])),
                 (np.array([0.0, 0.1, 0.05, 0.01]), np.array([1.0, -1.9, 0.95])),
                 (np.ones(1), np.array([1.0, -1.9, 0.95]))):
        whole = fit._iir(b, a, x)
        for M in (1, 17, 1500, 2999):
            y1, zf = fit._iir_state(b, a, x[:M], np.zeros(max(a.size, b.size) - 1))
            y2, _ = fit._iir_state(b, a, x[M:], zf)
            np.testing.assert_array_equal(np.concatenate((y1, y2)), whole)


def test_screening_bound_cuts_only_starts_that_cost_more():
    rng = np.random.default_rng(9)
    t = np.arange(3000) * 0.1
    u = np.where(np.sin(t / 9.0) > 0, 1.0, -2.0)
    u[:200] = 0.0
    y = 0.3 + np.convolve(u, np.exp(-np.arange(400) / 40.0) / 40.0)[: t.size]
    y = y + 0.01 * rng.standard_normal(t.size)
    sets = {"fotd": [np.array([v]) for v in (0.025, 0.01, 0.1, 1.0, 1e-4)],
            "sotd": [np.array(v) for v in ((0.1, 0.002), (0.5, 0.05), (0.05, 6e-4),
                                           (2.0, 1.0))],
            "soztd": [np.array(v) for v in ((0.1, 0.002), (0.5, 0.05), (0.05, 6e-4),
                                            (2.0, 1.0))]}
    for kind, starts in sets.items():
        cut = 0
        proj = fit.Projection(kind, t, u, y, 0.1, drift=False, initial_state=False)
        fresh = fit.Projection(kind, t, u, y, 0.1, drift=False, initial_state=False)
        for a in starts:
            for L in (0.0, 1.05, 7.3):
                c = fresh.cost(a, L)
                for limit in (0.0, 0.5 * c, c, 2.0 * c, np.inf):
                    got = proj.cost_below(a, L, limit)
                    if got is None:
                        cut += 1
                        assert c > limit
                    else:
                        assert got == c  # bit for bit the plain evaluation
        assert cut > 0, kind  # the bound does cut
