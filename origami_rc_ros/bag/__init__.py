"""Recording and reading runs as rosbag2 bags in MCAP storage (no ROS imports: rosbags, mcap)."""

from .errors import (BagDamagedError, BagError, BagExistsError, BagIncompleteError,
                     BagNotFoundError, ForeignFileError)
from .reader import BagReader, TopicInfo, check_bag_path
from .recover import RecoveryReport, recover_bag
from .types import project_typestore
from .writer import BAG_VERSION, BagWriter, header_stamp_ns
from .export import bag_arrays, bag_summary, export_bag

__all__ = ['BagDamagedError', 'BagError', 'BagExistsError', 'BagIncompleteError',
           'BagNotFoundError', 'ForeignFileError', 'BagReader', 'TopicInfo', 'check_bag_path',
           'RecoveryReport', 'recover_bag', 'project_typestore', 'BAG_VERSION', 'BagWriter',
           'header_stamp_ns', 'bag_arrays', 'bag_summary', 'export_bag']
