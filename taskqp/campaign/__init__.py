"""Randomized closed-loop safety campaigns: episodes drawn from one seed, run on Dask, judged by a coal referee.

``run_campaign(CampaignConfig(), seed, episodes)`` runs and returns the per-episode rows (also appended to a
JSON-lines file), ``summarize`` and ``format_report`` turn them into the tables of ``taskqp campaign``,
``replay_episode`` reruns one episode with its animation and figure. Dask is imported only when a campaign runs
(the ``campaign`` extra).
"""

from .config import CAMPAIGN_METHODS, CampaignConfig
from .draw import EpisodeSpec, draw_episode, episode_rng
from .episode import run_episode
from .referee import Referee
from .replay import replay_episode
from .report import format_report, summarize
from .runner import CampaignDependencyError, ResultsFileError, SchedulerError, read_results, run_campaign

__all__ = [
    "CAMPAIGN_METHODS",
    "CampaignConfig",
    "CampaignDependencyError",
    "EpisodeSpec",
    "Referee",
    "ResultsFileError",
    "SchedulerError",
    "draw_episode",
    "episode_rng",
    "format_report",
    "read_results",
    "replay_episode",
    "run_campaign",
    "run_episode",
    "summarize",
]
