"""Datasets and data transforms: keyframe demos on disk (:mod:`.dataset`), depth noise (:mod:`.noise`)."""
