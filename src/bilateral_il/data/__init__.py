"""data: the episode, the dataset store (LeRobot v3.0 layout with pyarrow), importers and preprocessing."""

from .episode import QUANTITIES, SIM_CHANNELS, UNITS, Episode, channel_names, channel_units, from_recording
from .store import DatasetError, DatasetInfo, load_dataset, read_info, write_episodes

__all__ = ["DatasetError", "DatasetInfo", "Episode", "QUANTITIES", "SIM_CHANNELS", "UNITS", "channel_names",
           "channel_units", "from_recording", "load_dataset", "read_info", "write_episodes"]
