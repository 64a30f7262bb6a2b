"""Synthetic speech-animation corpus: TTS voices with exact phone timings -> ARKit face and head targets."""
