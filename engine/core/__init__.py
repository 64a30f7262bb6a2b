"""Core types and file safety: errors, channel layouts, motion arrays, frame timing, frame ranges,
safe paths, pickles and npz files."""
