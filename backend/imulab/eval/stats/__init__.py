"""Rank tests for comparing attitude estimates (docs/algorithms.md, "Statistics").

Two analyses, and they answer different questions:

* :func:`thesis_analysis` reproduces the thesis: Friedman's rank-sum test on a blocks x treatments
  table of the *angles* (reference, EKF on filtered input, EKF on raw input), then Nemenyi's
  post-hoc test. It asks "do the three columns differ", not "which estimate is closer to the
  reference".
* :func:`error_block_analysis` is the sound one: it ranks the *absolute errors* of several
  estimators on blocks spaced beyond the error's autocorrelation time, so the blocks are close to
  independent, then runs Friedman, Nemenyi and Holm-corrected Wilcoxon signed-rank tests, and gives
  Demsar's critical difference.

References: M. Friedman, JASA 32 (1937) 675-701; P. B. Nemenyi, "Distribution-free multiple
comparisons", PhD thesis, Princeton (1963); J. Demsar, "Statistical Comparisons of Classifiers over
Multiple Data Sets", JMLR 7 (2006) 1-30; S. Holm, Scand. J. Statist. 6 (1979) 65-70.
"""

from imulab.eval.stats.blocks import (
    autocorrelation_time,
    error_block_analysis,
    paired_block_test,
    thesis_analysis,
)
from imulab.eval.stats.cd import cd_diagram, cd_figure
from imulab.eval.stats.rank_tests import (
    _friedman_statistic,
    critical_difference,
    friedman,
    holm,
    nemenyi,
    wilcoxon_pairs,
)
from imulab.eval.stats.results import (
    BlockAnalysis,
    CriticalDifference,
    FriedmanResult,
    NemenyiResult,
    PairedBlockTest,
    ThesisAnalysis,
    WilcoxonPair,
)
from imulab.eval.stats.verdict import verdict
from imulab.eval.verdicts import ALPHA

__all__ = [
    "ALPHA",
    "BlockAnalysis",
    "CriticalDifference",
    "FriedmanResult",
    "NemenyiResult",
    "PairedBlockTest",
    "ThesisAnalysis",
    "WilcoxonPair",
    "_friedman_statistic",
    "autocorrelation_time",
    "cd_diagram",
    "cd_figure",
    "critical_difference",
    "error_block_analysis",
    "friedman",
    "holm",
    "nemenyi",
    "paired_block_test",
    "thesis_analysis",
    "verdict",
    "wilcoxon_pairs",
]
