"""The screen-camera link: frame layout, coding, modulation, rendering, marker search, receiver."""
