"""Identification worker: FOTD/SOTD/SOZTD fits, metrics, tuning (never imports plc_runtime)."""
