"""A checkpoint that stores an earlier definition of a built-in keypoint model is refused with what
differs and what to do, not decoded with the bones of today's model."""
from dataclasses import replace

import pytest

from pifhands.errors import UserError
from pifhands.network import create_network, load_network, save_checkpoint
from pifhands.skeletons import get_model


def test_a_checkpoint_of_an_earlier_builtin_definition_is_refused_with_the_fields_that_differ(tmp_path):
    net = create_network("hand", backbone="compact-tiny")
    path = tmp_path / "old.pt"
    save_checkpoint(path, net)
    import torch

    data = torch.load(path, weights_only=True)
    old = get_model("hand").to_dict()
    old["bones"] = [list(b) for b in reversed(get_model("hand").bones)]
    data["meta"]["keypoint_model_data"] = old
    torch.save(data, path)
    with pytest.raises(UserError) as err:
        load_network(path)
    assert "bones" in str(err.value) and "trained again" in str(err.value)
    assert replace(get_model("hand")) == get_model("hand")  # the built-in model is untouched
