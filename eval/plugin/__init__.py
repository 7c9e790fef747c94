"""The LeRobot plugin entry: LeRobot imports this module by the distribution's name.

``lerobot_policy_repadapt`` (this package, installed from ``eval/plugin``) wires the project's
packages into LeRobot: importing it registers the ``repadapt`` policy type and the ``repadapt``
env type, so ``lerobot-train --policy.type=repadapt`` and ``lerobot-eval --policy.path=...
--env.type=repadapt --env.task=door`` work with no other import. It lives under ``eval`` because
``eval`` is the one package allowed to import both ``policies`` and ``dataset_tools``. LeRobot
finds the policy class (``modeling_repadapt.RepAdaptPolicy``) and the processor factory
(``processor_repadapt.make_repadapt_pre_post_processors``) next to the config module by its naming
convention; they are imported here too so that a broken module fails at plugin load.
"""

from eval.lerobot_env import RepAdaptEnvConfig
from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.modeling_repadapt import RepAdaptPolicy
from policies.repadapt.processor_repadapt import make_repadapt_pre_post_processors

__all__ = ["RepAdaptConfig", "RepAdaptEnvConfig", "RepAdaptPolicy", "make_repadapt_pre_post_processors"]
