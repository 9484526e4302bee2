"""Live use: a camera or stream tracked, fitted and sent to avatar apps as it happens.

:mod:`.source` (frames decoded on a thread, only the newest kept), :mod:`.fitter` (the
pose method one frame at a time, calibrated once), :mod:`.protocols` (the VMC, Live Link
Face and iFacialMocap packets), :mod:`.outputs` (UDP senders and the recording) and
:mod:`.session` (the loop). ``facemime live`` is the command.
"""

from .fitter import Calibration, LiveFitter, LiveFrame
from .outputs import IfmOutput, LiveLinkOutput, Recorder, VmcOutput
from .protocols import ifm_packet, livelink_packet, vmc_bundle
from .session import LiveStats, calibrate_on_stream, run_live
from .source import LiveInput, LiveSource, NewestFrame, StreamStalled, camera_input

__all__ = ["Calibration", "LiveFitter", "LiveFrame", "IfmOutput", "LiveLinkOutput",
           "Recorder", "VmcOutput", "ifm_packet", "livelink_packet", "vmc_bundle",
           "LiveStats", "calibrate_on_stream", "run_live", "LiveInput", "LiveSource",
           "NewestFrame", "StreamStalled", "camera_input"]
