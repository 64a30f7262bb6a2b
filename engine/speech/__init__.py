"""Speech: the audio front end, the phone set, letter-to-sound, forced alignment, speech
recognition, transcript constraints."""
