"""Randomized closed-loop safety campaigns: episodes drawn from one seed, judged by an independent referee."""
