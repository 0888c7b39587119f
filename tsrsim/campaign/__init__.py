"""Campaigns: Monte Carlo dispersions and parameter sweeps of a scenario (docs: README,
"Campaigns"). A campaign file (:mod:`.spec`) gives its samples (:mod:`.sampling`); each runs
in a worker (:mod:`.worker`) on an engine (:mod:`.runner`), its row streamed to
``results.parquet`` (:mod:`.store`); :mod:`.report` writes ``report.md`` and figures."""
from tsrsim.campaign.runner import CampaignInterrupted, CampaignRun, run_campaign
from tsrsim.campaign.sampling import samples
from tsrsim.campaign.spec import Campaign, load_campaign

__all__ = ["Campaign", "CampaignInterrupted", "CampaignRun", "load_campaign", "run_campaign", "samples"]
