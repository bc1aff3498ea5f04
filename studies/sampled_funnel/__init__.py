"""The sampled-data funnel law study (README.md beside this file)."""
