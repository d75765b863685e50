"""The paper's tables and figures from evaluated run directories (``tcmdp report``)."""
