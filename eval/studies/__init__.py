"""Studies that train as they evaluate (the RQ3 world-model study, the MGH RQ1/RQ2 study): the only eval code
that trains."""
