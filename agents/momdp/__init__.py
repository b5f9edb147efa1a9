"""Chapter 5: mixed-observability MDPs of a robot under noisy sensing, and their solver."""
