"""The earthworm-like crawler of the paper's section 5: the robot (two Miura-ori strips and a
bridge on a ground plane), its compiled dynamics with anchors, the gait's training and closed
loop, and the crawler state.  Imports nothing from ROS; the figures are in
``origami_rc_ros.crawler.plots`` (matplotlib, imported only there)."""

from .gait import (GAIT_PATTERN, GAIT_PERIOD, CrawlerReservoir, GaitSettings, anchor_slip,
                   gait_targets, heading, run_locomotion, run_gait, train_gait, turn_grip)
from .robot import Crawler, CrawlerDesign, build_crawler
from .state import BodyTracker, CrawlerStateSample, GaitPhase, gait_phase

__all__ = [
    'GAIT_PATTERN', 'GAIT_PERIOD', 'BodyTracker', 'Crawler', 'CrawlerDesign', 'CrawlerReservoir',
    'CrawlerStateSample', 'GaitPhase', 'GaitSettings', 'anchor_slip', 'build_crawler',
    'gait_phase', 'gait_targets', 'heading', 'run_locomotion', 'run_gait', 'train_gait',
    'turn_grip',
]
