"""Core types and file safety: errors, channel layouts, motion arrays, frame timing, safe paths and pickles."""
