"""The flight record: the MCAP channels and their encoders, the recorder (in process or in a process of its own), and reading logs back."""
