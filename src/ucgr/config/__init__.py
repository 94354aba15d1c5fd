"""A run's settings: what each is (``settings``: the ``Config`` dataclass, one field per setting, the
source of every flag and configuration-file key), how it is checked (``checks``: ``validate`` before
any compilation, ``from_dict``, configuration files) and what an unset one becomes for a task
(``defaults``: ``resolve``). The names below are the ones the rest of the library uses.
"""

from ucgr.config.checks import from_dict, load_config_file, validate, validated
from ucgr.config.defaults import (ACTION_SPACE_DEFAULTS, FAMILY_DEFAULTS, LAYOUT_DEFAULTS, PAPER_STEPS_PER_UPDATE,
                                  family, for_actions, paper_updates_per_round, ratio_text, resolve, resolved)
from ucgr.config.settings import (ENERGIES, EVAL_SETS, LOGGERS, METHODS, ON_REACH, SA_ENCODERS, SETTINGS,
                                  UCGR_CANDIDATES, UCGR_ROWS, Config)

__all__ = ["ACTION_SPACE_DEFAULTS", "ENERGIES", "EVAL_SETS", "FAMILY_DEFAULTS", "LAYOUT_DEFAULTS", "LOGGERS",
           "METHODS", "ON_REACH", "PAPER_STEPS_PER_UPDATE", "SA_ENCODERS", "SETTINGS", "UCGR_CANDIDATES",
           "UCGR_ROWS", "Config", "family", "for_actions", "from_dict", "load_config_file",
           "paper_updates_per_round", "ratio_text", "resolve", "resolved", "validate", "validated"]
