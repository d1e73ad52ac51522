"""Contracts of msk.control.options: every controller declares its options with types and defaults; an
unknown option is an error naming it and the valid ones; the caller's mapping is never changed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from msk.app.run import split_settings
from msk.control.controller import REGISTRY, ControlContext, controller_class, make_controller
from msk.control.options import (
    AdaptiveOptions,
    BacksteppingOptions,
    ControllerOptions,
    DscOptions,
    controller_spec,
)
from msk.core.errors import InputError
from msk.ecu import dsc_ecu
from msk.io.control_toml import load_control_params
from msk.model.path import MusclePaths


@pytest.fixture(scope="module")
def ctx_of():
    from msk.model import load_robot

    robot = load_robot("sphere5")
    params = load_control_params(robot)
    kin = MusclePaths(robot)
    return lambda options: ControlContext(robot, params, kin, None, options)


def test_every_registered_controller_declares_typed_options():
    for name, spec in REGISTRY.items():
        cls = controller_class(name)
        assert cls.name == name and cls.options_type() is spec.options
        assert issubclass(spec.options, ControllerOptions) and spec.options.names()[0] == "weights"
        for opt, kind, _default, help_text in spec.options.describe():
            assert kind and help_text, (name, opt)
        assert spec.options() == spec.options.parse({}, name)  # every option has a default


def test_defaults():
    assert DscOptions() == DscOptions(weights=None, ecu_length_rate=True, extrapolate=True, derivatives=False)
    assert BacksteppingOptions().derivatives is True and AdaptiveOptions().printed_gamma_sign is False
    assert AdaptiveOptions().mf_input is None


def test_parse_converts_command_line_strings():
    o = AdaptiveOptions.parse({"extrapolate": "false", "derivatives": "1", "mf_gamma": "2.5",
                               "mf_input": "force", "weights": "1,2,3,4,5"}, "dsc-adaptive")
    assert (o.extrapolate, o.derivatives, o.mf_gamma, o.mf_input) == (False, True, 2.5, "force")
    assert o.weights == (1.0, 2.0, 3.0, 4.0, 5.0)
    assert DscOptions.parse({"weights": "[1, 2]", "extrapolate": False}, "dsc").weights == (1.0, 2.0)
    assert DscOptions.parse({"weights": np.ones(2)}, "dsc").weights == (1.0, 1.0)


@pytest.mark.parametrize(("name", "values", "words"), [
    ("dsc", {"extrapolat": True}, ["'extrapolat'", "did you mean extrapolate?", "valid: weights, ecu_length_rate"]),
    ("cfc", {"extrapolate": True}, ["'extrapolate'", "controller cfc", "valid: weights"]),
    ("dsc-jf", {"mf_input": "force"}, ["'mf_input'", "printed_gamma_sign"]),
    ("dsc", {"extrapolate": "maybe"}, ["extrapolate", "expected true or false"]),
    ("dsc-mf", {"mf_input": "speed"}, ["mf_input", "force, length-rate"]),
    ("dsc-mf", {"mf_gamma": "nan"}, ["mf_gamma", "finite"]),
    ("dsc", {"weights": "a,b"}, ["weights", "number"]),
])
def test_bad_options_name_the_key_and_the_valid_ones(name, values, words):
    with pytest.raises(InputError) as e:
        controller_spec(name).options.parse(values, name)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_controllers_check_and_never_change_the_callers_options(ctx_of):
    opts = {"extrapolate": False}
    ctl = make_controller("backstepping", ctx_of(opts))
    assert opts == {"extrapolate": False}                       # not mutated (no setdefault)
    assert ctl.derivatives is True and ctl.extrapolate is False
    g = ctl.ecu_gains()
    assert np.all(g[:, dsc_ecu.G_DERIV] == 1.0) and np.all(g[:, dsc_ecu.G_EXTRAP] == 0.0)
    with pytest.raises(InputError, match="'extrapolat'.*did you mean extrapolate"):
        make_controller("dsc", ctx_of({"extrapolat": False}))


def test_one_default_for_dsc_extrapolation(ctx_of):
    """dsc_gains and the DSC option agree: phi_1 is extrapolated unless asked otherwise."""
    import inspect

    default = inspect.signature(dsc_ecu.dsc_gains).parameters["extrapolate"].default
    assert default is True and DscOptions().extrapolate is True
    ctl = make_controller("dsc", ctx_of({}))
    g = ctl.ecu_gains()
    assert np.all(g[:, dsc_ecu.G_EXTRAP] == 1.0) and np.all(g[:, dsc_ecu.G_LOCAL] == 1.0)
    same = dsc_ecu.dsc_gains(ctl.robot, ctl.Lambda2, ctl.Lambda3, ctl.mu1, ctl.mu2)
    np.testing.assert_array_equal(g, same)


def test_weights_reach_the_force_distribution(ctx_of):
    ctl = make_controller("cfc", ctx_of({"weights": [1, 2, 3, 4, 5]}))
    w = np.array([1.0, 2, 3, 4, 5])
    np.testing.assert_allclose(np.diag(ctl.distributor._P), 2 * w * w)    # P = 2 W^2 (Eq. 5.28)


def test_split_settings_sends_options_and_parameters_apart():
    params, opts = split_settings("dsc", {"Kd": "10", "extrapolate": "false", "cfc.P": "5"}, {"weights": [1.0]})
    assert params == {"Kd": "10", "cfc.P": "5"}
    assert opts == {"weights": [1.0], "extrapolate": "false"}
    with pytest.raises(InputError) as e:
        split_settings("cfc", {"extrapolate": "false"})
    msg = str(e.value)
    assert "'extrapolate'" in msg and "options of cfc: weights" in msg and "control parameters: Kd" in msg
    with pytest.raises(InputError, match="ambiguous"):
        split_settings("dsc", {"P": "1"})


def test_options_dataclasses_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DscOptions().extrapolate = False  # type: ignore[misc]
