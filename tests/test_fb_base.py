"""The function-block base: declarations, persistent state, cold/warm start, snapshots."""

import pytest

from function_blocks.base import FunctionBlock, Var


class Integrator(FunctionBlock):
    """y := y + k*x*dt; n counts calls. y is RETAIN."""

    VAR_INPUT = {"x": Var(float, 0.0), "k": Var(float, 1.0)}
    VAR_OUTPUT = {"y": Var(float, 0.0, retain=True)}
    VAR = {"n": Var(int, 0)}

    def execute(self, dt: float) -> None:
        self.y += self.k * self.x * dt
        self.n += 1


class Pair(FunctionBlock):
    """Two nested integrators: a block that contains block instances."""

    VAR_INPUT = {"x": Var(float, 0.0)}
    VAR_OUTPUT = {"total": Var(float, 0.0)}
    VAR = {"a": Var(Integrator), "b": Var(Integrator, {"k": 2.0})}

    def execute(self, dt: float) -> None:
        self.total = self.a(dt, x=self.x).y + self.b(dt, x=self.x).y


def test_state_persists_between_calls_and_inputs_stick():
    fb = Integrator()
    fb(0.5, x=2.0)
    fb(0.5)  # x keeps its last value, like an unconnected ST input
    assert fb.y == pytest.approx(2.0)
    assert fb.n == 2


def test_unknown_input_is_rejected_with_its_name():
    fb = Integrator()
    with pytest.raises(TypeError, match="'z' is not a VAR_INPUT"):
        fb(0.1, z=1.0)
    with pytest.raises(TypeError, match="'y' is not a VAR_INPUT"):
        fb(0.1, y=1.0)  # outputs are not writable through the call


def test_constructor_overrides_are_initial_values_for_cold_start():
    fb = Integrator(k=3.0)
    fb(1.0, x=1.0)
    assert fb.y == pytest.approx(3.0)
    fb.cold_start()
    assert (fb.y, fb.n, fb.k, fb.x) == (0.0, 0, 3.0, 0.0)


def test_snapshot_restore_round_trip_and_is_a_copy():
    fb = Integrator()
    fb(1.0, x=1.0)
    snap = fb.snapshot()
    fb(1.0, x=1.0)
    assert fb.y == pytest.approx(2.0)
    fb.restore(snap)
    assert (fb.y, fb.n) == (pytest.approx(1.0), 1)
    snap["y"] = 99.0
    assert fb.y == pytest.approx(1.0)


def test_warm_start_keeps_only_retain_variables():
    fb = Integrator()
    for _ in range(4):
        fb(0.25, x=4.0)
    retained = fb.snapshot(retain_only=True)
    assert set(retained) == {"y"}
    fb.warm_start(retained)
    assert fb.y == pytest.approx(4.0)
    assert fb.n == 0 and fb.x == 0.0


def test_nested_blocks_are_separate_instances_and_snapshot_recursively():
    p1, p2 = Pair(), Pair()
    p1(1.0, x=1.0)
    assert p1.total == pytest.approx(3.0)
    assert p2.a.y == 0.0
    snap = p1.snapshot()
    assert snap["b"]["y"] == pytest.approx(2.0)
    p1(1.0)
    p1.restore(snap)
    assert p1.a.y == pytest.approx(1.0) and p1.b.y == pytest.approx(2.0)
    with pytest.raises(KeyError, match="unknown variable 'zz'"):
        p1.restore({"zz": 1})


def test_a_name_declared_in_two_sections_is_a_declaration_error():
    with pytest.raises(TypeError, match="declared in VAR_INPUT and VAR_OUTPUT"):

        class Bad(FunctionBlock):  # noqa: F841 - the class statement itself must fail
            VAR_INPUT = {"q": Var(bool, False)}
            VAR_OUTPUT = {"q": Var(bool, False)}
