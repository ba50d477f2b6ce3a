"""Lab sessions: protocol parsing, session runners, crash-safe logs, simulated observers and the CLI."""
