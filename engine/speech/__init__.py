"""Speech: the audio front end, the phone set, letter-to-sound, forced alignment, transcript constraints."""
