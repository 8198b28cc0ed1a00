"""The writers of the doc tables that ``make docs`` refreshes, one module per page."""
