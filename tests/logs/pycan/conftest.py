# The vendored harness defines an abstract TestCase; only tests/logs/test_canio_harness.py runs it.
collect_ignore = ["rw_harness.py", "message_helper.py", "data/example_data.py"]
