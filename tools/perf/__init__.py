"""Speed and size measurements. Each script prints a table and writes its section
of docs/performance.md; none of them runs in the test suite."""
