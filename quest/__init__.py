"""Watson-Pelli QUEST for Yes/No detection (log10 intensity), with Psychtoolbox semantics.

- :class:`Quest` — one staircase (QuestCreate/QuestUpdate/QuestQuantile/QuestMean/QuestSd/
  QuestMode/QuestPdf/QuestP/QuestRecompute), replayable from its log (``to_dict``/``from_dict``,
  ``Quest.replay``).
- :class:`QuestStaircase` — a run with a stopping rule (``n_trials`` and/or ``stop_sd``).
- :func:`beta_analysis` — QuestBetaAnalysis: the run refitted with beta free.
- :class:`QuestPlus` — QUEST+ over threshold, slope, false-alarm and lapse rates.
- :class:`SimulatedYesNoObserver` — for tests and benchmarks, with an explicit ``rng``.

Only numpy is imported.
"""

from quest.beta import BETA_GRID, BetaAnalysis, beta_analysis
from quest.grid import QuestRangeWarning
from quest.observer import SimulatedYesNoObserver
from quest.params import QuestParams
from quest.psychometric import p_yes, p_yes_at_threshold
from quest.quest import METHODS, Quest
from quest.questplus import PARAMETERS, QuestPlus, QuestPlusEstimate
from quest.staircase import QuestStaircase
from quest.weibull import PsychometricTable, best_quantile_order, psychometric_table, weibull_log10

__all__ = [
    "BETA_GRID",
    "BetaAnalysis",
    "METHODS",
    "PARAMETERS",
    "PsychometricTable",
    "Quest",
    "QuestParams",
    "QuestPlus",
    "QuestPlusEstimate",
    "QuestRangeWarning",
    "QuestStaircase",
    "SimulatedYesNoObserver",
    "best_quantile_order",
    "beta_analysis",
    "p_yes",
    "p_yes_at_threshold",
    "psychometric_table",
    "weibull_log10",
]
