"""Chapter 3: CTMDPs, CSL control synthesis, bounded until, uniformisation, long-run averages."""
