"""The data-parallel helpers of the trainers: see :mod:`wlocomotion.utils.distributed`.

They live in :mod:`wlocomotion.utils` because :class:`~wlocomotion.modules.policies.RunningNorm`
(a lower layer than training) merges its statistics over all ranks too.
"""

from ..utils.distributed import (  # noqa: F401  (re-exported for the trainers and the recipes)
    __all__,
    all_reduce_grads,
    any_flag,
    broadcast_module,
    init_from_env,
    is_distributed,
    mean_scalars,
    mean_tensor,
    merged_moments,
    rank,
    world_size,
)
