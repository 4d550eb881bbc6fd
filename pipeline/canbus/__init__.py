"""The test car's CAN bus: DBC loading, the signal map onto canonical channels, E2E protection, encoding of
simulated runs into frames, and reading/writing logs through python-can (one writer/reader per format)."""
