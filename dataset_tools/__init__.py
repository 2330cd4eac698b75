"""Operations on flight logs and LeRobot datasets: info, validate, subsample, split, merge, relabel, recover.

Each edit is a free function that writes a new dataset or log (never in place),
staged beside the output and moved into place only when complete.
"""
