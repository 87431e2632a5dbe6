"""wlocomotion: quadruped locomotion learning on batched Newton + MuJoCo-Warp worlds.

Layers (lower never import higher): ``robots`` → ``sim`` → ``envs`` → modules/training → export → runtime.
Import the sub-packages you need, e.g. ``from wlocomotion.envs import TrotEnv``.
"""

__version__ = "0.1.0"
