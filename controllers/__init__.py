"""Scripted controllers (STSMC, FOPID, PID) acting as policies. Depends on agv_env only."""
