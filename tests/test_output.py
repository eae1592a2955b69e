"""The command's fast constructors against the dataclass's own: ``new_command`` against
``Command(...)``, ``with_changes`` against ``dataclasses.replace``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hqp_hybrid.output import Command, new_command, with_changes

TAU = np.arange(7.0)


def _same(a: Command, b: Command) -> None:
    for f in dataclasses.fields(Command):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x is y
        elif isinstance(x, float) and np.isnan(x):
            assert np.isnan(y), f.name
        else:
            assert x == y and type(x) is type(y), f.name


@pytest.mark.parametrize(
    "values",
    [
        {},
        {"status": "fast_path", "backend": "daqp", "f_n": 9.5, "f_star": 10.2, "f_cmd": 10.0},
        {"active": ("tau_max[3]",), "degraded": ("motion",), "fault": "force_level",
         "iterations": 4, "residuals": {"force": 0.0}, "scale": 0.4, "torque_margin": 0.2,
         "flags": ("wrench_held",)},
    ],
)  # fmt: skip
def test_new_command_is_the_constructors(values):
    _same(new_command(TAU, "contact", **values), Command(tau=TAU, mode="contact", **values))


def test_new_command_makes_a_residuals_dict_per_command_and_stays_frozen():
    a, b = new_command(TAU, "free"), new_command(TAU, "free")
    assert a.residuals == {} and a.residuals is not b.residuals
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.fault = "x"  # type: ignore[misc]
    _same(a, Command(tau=TAU, mode="free"))


def test_with_changes_is_replace():
    cmd = Command(tau=TAU, mode="contact", status="qp", flags=("a",), f_n=3.0)
    for changes in ({"flags": ("a", "b")}, {"fault": "singular"}, {"flags": (), "fault": None}):
        new = with_changes(cmd, **changes)
        _same(new, dataclasses.replace(cmd, **changes))
        assert new is not cmd
    _same(cmd, Command(tau=TAU, mode="contact", status="qp", flags=("a",), f_n=3.0))  # unchanged
