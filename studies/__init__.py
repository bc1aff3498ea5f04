"""Studies: designs measured and not adopted, kept runnable from a checkout (not shipped)."""
