"""Method parameters: values that would only break the run later are refused at once."""

import math

import pytest

from torquemin.errors import MethodError
from torquemin.methods import make_method


@pytest.mark.parametrize("method, key", [("mbp", "weight_current"), ("mtnd", "damping"),
                                         ("mbpb", "weight_future")])
@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_non_finite_float_parameter_is_refused(method, key, value):
    with pytest.raises(MethodError, match=f"{key}.*finite number"):
        make_method(method, **{key: value})


def test_cli_refuses_infinite_weight_in_one_line(capsys):
    from torquemin.cli import main

    assert main(["run", "-s", "short", "-m", "mbp", "-p", "weight_current=inf"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: param:") and "\n" not in err
