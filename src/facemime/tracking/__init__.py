"""Tracking: frames in, one face's landmarks out.

- :mod:`.frames`: RGB frames with timestamps from videos, photos and image sequences;
- :mod:`.tracker`: MediaPipe's FaceLandmarker over the frames;
- :mod:`.subject`: following one subject when several faces are in view;
- :mod:`.track`: the :class:`~.track.Track` that comes out (``.npz``);
- :mod:`.canonical`: MediaPipe's canonical face mesh, from the landmarker bundle.
"""

from __future__ import annotations

from .frames import Frame, FrameReader, SourceInfo, open_frames
from .track import Track
from .tracker import TRACKER_MODES, TrackOptions, load_or_track, track

__all__ = ["Frame", "FrameReader", "SourceInfo", "open_frames", "Track", "track", "load_or_track",
           "TrackOptions", "TRACKER_MODES"]
