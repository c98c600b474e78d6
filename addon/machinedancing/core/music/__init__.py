# SPDX-License-Identifier: GPL-3.0-or-later
"""Music: songs, their features and their beats (second stage).

Takes in: audio files (wav, flac, ogg, mp3), beats files, or a motion without a song.
Gives out: the paper's 32-d MFCC + ΔMFCC frames (``audio``); a ``beats.BeatGrid`` (beat
times and 4/4 bar positions) tracked from the song (``beat_evidence`` → ``beat_tracking``, the
half-beat phase and the beats of low confidence by ``beat_phase``), read from a beats file,
corrected by the user (``beat_edits``) or estimated from the dance itself (``motion_beats``);
synthesised songs with known beats (``synth``, also rock stress songs); scores of the tracker
against reference beats (``beat_evaluation``), its fitted weights refitted song by song (``beat_refit``).
"""
