"""The LeRobot plugin entry: LeRobot imports this module by the distribution's name.

Importing it registers the ``repadapt`` policy type (and, once evaluation lands, the
``repadapt`` env type), so ``lerobot-train --policy.type=repadapt`` works with no other import.
"""

from policies.repadapt.configuration_repadapt import RepAdaptConfig

__all__ = ["RepAdaptConfig"]
