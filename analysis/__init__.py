"""The paper's analyses and figures (landscape, co-optimization records, report), from record tables only."""
