"""The Method interface, its registry, and the contract every method keeps."""

import dataclasses

import numpy as np
import pytest

from core import (
    DEFAULT_METHOD,
    InvalidParameterError,
    JacobianEstimator,
    Method,
    MethodSettings,
    MissingInputError,
    NonFiniteError,
    NumericalError,
    Observation,
    ShapeError,
    UnknownMethodError,
    make_method,
    method_class,
    method_names,
)
from tests.support.planar_model import planar_observation as obs

NAMES = (
    "adaptive_wpinv",
    "adaptive_pinv",
    "adaptive_gradient_projection",
    "adaptive_wln",
    "calibrated_ibvs",
)
TRUE_J = np.array([[-8.9, -5.5]])


def build(name: str, **kw: object) -> Method:
    kw.setdefault("joint_ranges_deg", [None, (47.0, 53.0)])
    return make_method(name, MethodSettings(J0=np.array([[-10.0, -1.0]]), **kw))  # type: ignore[arg-type]


def step(method: Method, o: Observation):
    return method.step(o, true_jacobian=TRUE_J if method.oracle else None)


def test_registry_lists_the_five_methods_the_paper_first() -> None:
    assert method_names() == NAMES
    assert DEFAULT_METHOD == "adaptive_wpinv"
    for name in NAMES:
        cls = method_class(name)
        assert cls.name == name and cls.title and cls.reference
        assert cls.oracle == (name == "calibrated_ibvs")
    assert [n for n in NAMES if method_class(n).uses_alpha] == ["adaptive_wpinv"]


def test_unknown_name_is_a_named_error_listing_the_known_ones() -> None:
    with pytest.raises(UnknownMethodError, match=r"method: unknown method 'ibvs'.*adaptive_wln"):
        make_method("ibvs", MethodSettings(J0=np.ones((1, 2))))
    with pytest.raises(InvalidParameterError):  # UnknownMethodError is one
        method_class("")


@pytest.mark.parametrize("name", NAMES)
def test_each_method_returns_a_complete_read_only_record(name: str) -> None:
    method = build(name)
    rec = step(method, obs())
    assert rec.method == name and rec.oracle == method.oracle and rec.k == 0
    assert rec.u_deg.shape == (2,) and rec.jhat.shape == (1, 2)
    assert rec.phi.shape == (2, 2) and rec.j_pinv.shape == (2, 1)
    np.testing.assert_allclose(rec.e_px, [10.0])
    np.testing.assert_allclose(rec.jhat, TRUE_J if method.oracle else [[-10.0, -1.0]])
    assert rec.u_ff_deg is None  # feed-forward off by default
    assert (rec.phi1 is not None) == (name == "adaptive_wpinv")
    assert (rec.u_null_deg is not None) == (name == "adaptive_gradient_projection")
    assert rec.limit_scale == 1.0 and rec.clamped == ()
    # the task part always pushes the feature toward the target: J u ≈ −K e
    assert float((rec.jhat @ rec.u_deg)[0]) == pytest.approx(-0.5, rel=1e-6)
    with pytest.raises(ValueError):
        rec.u_deg[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.k = 1  # type: ignore[misc]
    assert step(method, obs(109.0)).k == 1


@pytest.mark.parametrize("name", NAMES)
def test_only_the_oracle_is_handed_the_true_jacobian(name: str) -> None:
    method = build(name)
    if method.oracle:
        with pytest.raises(MissingInputError, match="true_jacobian"):
            method.step(obs())
        with pytest.raises(ShapeError, match="true_jacobian"):
            method.step(obs(), true_jacobian=np.ones((2, 2)))
        with pytest.raises(NonFiniteError, match="true_jacobian"):
            method.step(obs(), true_jacobian=np.array([[np.nan, 1.0]]))
    else:
        with pytest.raises(InvalidParameterError, match=r"true_jacobian: .* not an oracle"):
            method.step(obs(), true_jacobian=TRUE_J)
    assert step(method, obs()).k == 0  # nothing was consumed by the refused calls


@pytest.mark.parametrize("name", NAMES)
def test_feedforward_needs_the_next_target_and_adds_jsharp_delta_xd(name: str) -> None:
    plain, ff = build(name), build(name, feedforward=True)
    assert ff.feedforward and not plain.feedforward
    with pytest.raises(MissingInputError, match="next_target_px"):
        step(ff, obs())
    a = step(plain, obs(next_target_px=np.array([103.0])))  # ignored without feed-forward
    b = step(ff, obs(next_target_px=np.array([103.0])))
    assert b.u_ff_deg is not None
    np.testing.assert_allclose(b.u_ff_deg, b.j_pinv @ [3.0], rtol=1e-12)
    np.testing.assert_allclose(b.u_deg, a.u_deg + b.u_ff_deg, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_malformed_observation_is_rejected_naming_the_field(name: str) -> None:
    method = build(name)
    with pytest.raises(NonFiniteError, match="features_px"):
        step(method, obs(float("nan")))
    with pytest.raises(ShapeError, match="theta_deg"):
        step(method, obs(theta=(1.0, 2.0, 3.0)))
    with pytest.raises(InvalidParameterError, match="period_s"):
        step(method, dataclasses.replace(obs(), period_s=0.0))
    with pytest.raises(ShapeError, match="next_target_px"):
        step(build(name, feedforward=True), obs(next_target_px=np.zeros(2)))
    assert step(method, obs()).k == 0


@pytest.mark.parametrize("name", NAMES)
def test_live_parameters_are_validated(name: str) -> None:
    method = build(name)
    with pytest.raises(InvalidParameterError, match="gain"):
        method.set_gain(-1.0)
    np.testing.assert_allclose(method.gain, [[0.05]])
    method.set_gain(0.1)
    np.testing.assert_allclose(method.gain, [[0.1]])
    with pytest.raises(ShapeError, match="joint_ranges_deg"):
        method.set_joint_ranges([None])
    method.set_joint_ranges([None, (40.0, 60.0)])
    if method.uses_alpha:
        method.set_alpha((0.0, 1.0, 0.0))
    else:
        with pytest.raises(InvalidParameterError, match="alpha"):
            method.set_alpha((0.0, 1.0, 0.0))
    if method.supports_strict_limits:
        method.strict_limits = True
        assert method.strict_limits
    else:
        with pytest.raises(InvalidParameterError, match="strict_limits"):
            method.strict_limits = True
        method.strict_limits = False
        assert not method.strict_limits


@pytest.mark.parametrize("name", NAMES)
def test_replaced_command_is_what_the_estimate_learns_from(name: str) -> None:
    method = build(name)
    with pytest.raises(InvalidParameterError, match="u_deg"):
        method.replace_last_command([0.0, 0.0])
    step(method, obs(110.0))
    sent = np.array([-0.01, -0.001])
    method.replace_last_command(sent)
    r1 = step(method, obs(109.0))
    if method.oracle:
        np.testing.assert_allclose(r1.jhat, TRUE_J)  # an oracle learns nothing
    else:
        est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
        np.testing.assert_allclose(r1.jhat, est.update(np.array([-1.0]), sent))


@pytest.mark.parametrize("name", NAMES)
def test_reset_restarts_from_the_initial_state(name: str) -> None:
    method = build(name)
    first = step(method, obs())
    step(method, obs(105.0, theta=(31.0, 51.0)))
    method.reset()
    again = step(method, obs())
    assert again.k == 0
    np.testing.assert_array_equal(again.u_deg, first.u_deg)
    np.testing.assert_array_equal(again.jhat, first.jhat)


@pytest.mark.parametrize("name", NAMES)
def test_runaway_command_raises_numerical_error(name: str) -> None:
    method = make_method(
        name, MethodSettings(J0=np.array([[-1e-3, 1e-3]]), max_step_deg=10.0, gain=0.5)
    )
    J = np.array([[-1e-3, 1e-3]])
    with pytest.raises(NumericalError, match="u_deg"):
        method.step(obs(1e5, 0.0), true_jacobian=J if method.oracle else None)


def test_settings_are_validated_by_the_method_naming_the_field() -> None:
    with pytest.raises(InvalidParameterError, match="k_H_deg2"):
        build("adaptive_gradient_projection", k_H_deg2=-1.0)
    with pytest.raises(ValueError, match="cap"):
        build("adaptive_wln", wln_cap=0.5)
    with pytest.raises(InvalidParameterError, match="gain"):
        build("calibrated_ibvs", gain=0.0)
    with pytest.raises(ShapeError, match="joint_ranges_deg"):
        build("adaptive_pinv", joint_ranges_deg=[None])


def test_each_methods_own_settings_are_method_settings_fields() -> None:
    fields = set(MethodSettings.__dataclass_fields__)
    for name in NAMES:
        assert set(method_class(name).settings) <= fields, name
