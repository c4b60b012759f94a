"""The study's reproduction on the SUMO side: its cells through the batch runner, and REPORT.md."""
