"""A study's data out of the store, one module a format.

`rows` is the one answer-per-row view that JSON Lines (`jsonl`) and CSV (`csv_text`)
stream; `parquet` writes one table per entity (`tables` derives them from the models,
secrets left out), with each preference clip's trajectory fragment and re-render
fields added (`fragments`); the `imitation` format adds the pairwise preferences
(`pairs`) that imitation's `PreferenceDataset` holds. docs/exports.md is the schema.
"""
