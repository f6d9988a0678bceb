"""The drone that is not there: vehicle models, firmware behaviour, emulator servers."""
