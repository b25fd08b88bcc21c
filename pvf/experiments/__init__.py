"""The paper's two experiments (SPEC §5), reproduced on the simulated system, with baselines."""
