"""The presets: an unknown one lists the valid ones."""

import pytest

from safediff.config import preset


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ValueError, match="cpu"):
        preset("huge")
