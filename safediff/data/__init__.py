"""The data: random-action trajectories collected on a robot of the benchmark (`dataset`), stored
as our `.npz` file or exchanged as a Minari dataset (`minari`, an optional extra), which is what
every model is trained on.

    from safediff.data import Dataset, collect
"""

from safediff.data.dataset import Dataset, collect, next_states

__all__ = ["Dataset", "collect", "next_states"]
