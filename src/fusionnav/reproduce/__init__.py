"""`fusionnav reproduce`: the paper's study end to end (profiles, resumable stages, report)."""
