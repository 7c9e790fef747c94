"""The LeRobot plugin entry: LeRobot imports this module by the distribution's name.

Importing it registers the ``repadapt`` policy type, so ``lerobot-train --policy.type=repadapt``
and ``lerobot-eval --policy.path=...`` work with no other import. LeRobot finds the policy class
(``modeling_repadapt.RepAdaptPolicy``) and the processor factory
(``processor_repadapt.make_repadapt_pre_post_processors``) next to the config module by its
naming convention; they are imported here too so that a broken module fails at plugin load.
"""

from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.modeling_repadapt import RepAdaptPolicy
from policies.repadapt.processor_repadapt import make_repadapt_pre_post_processors

__all__ = ["RepAdaptConfig", "RepAdaptPolicy", "make_repadapt_pre_post_processors"]
