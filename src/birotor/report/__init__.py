"""Reproduction of the paper: figures, Table 4 and the HTML report (``birotor reproduce``)."""
