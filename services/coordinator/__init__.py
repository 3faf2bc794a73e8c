"""The coordinator: find, grab, drop off and stack objects by their ID alone."""
