"""ILPO Studio's library: imitation learning from observations with latent policies.

ILPO (Edwards et al., 2019), ILPO-MP and guided ILPO-MP (Struckmeier & Kyrki), the experts
and datasets they learn from, and the diagnostics of mode collapse. Importing ``ilpo`` is
cheap: torch is imported only by the modules that train (``networks``, ``training``,
``remapping``, ``running``). docs/architecture.md maps the subpackages.
"""

__version__ = "0.1.0"

from ilpo import _moved

_moved.install()
