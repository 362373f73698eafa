"""Figure reports: the paper's figures of one or more runs, a metrics table and a static page.

``figures`` needs matplotlib (``pip install -e ".[report]"``) and is imported only when a report
is written, so the rest of handeye works without it.
"""
