"""The flight controller: inner attitude loops, outer P/PI loops, trajectories and designs."""
