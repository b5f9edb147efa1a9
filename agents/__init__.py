"""A robot of the swarm: its pure planning core (logic, planning) and its process."""
