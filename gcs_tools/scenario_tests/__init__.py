"""Automated scenario tests (issue 11): YAML files flown in simulation time (`schema`, `engine`,
`checks`), a MAVLink-only ground station (`ground`), the embedded and split backends, the runner
(processes, Dask, JUnit, sweeps) and `gcs scenario` (`cli`). SCENARIOS.md says how to write one."""
