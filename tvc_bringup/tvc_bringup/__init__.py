"""Bring-up, recording and replay of the tvc-hil suite (tvc hil, tvc record, tvc replay)."""
