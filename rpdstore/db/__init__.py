"""The database layer: engines and transactions, schema, migrations.

``engine`` owns every SQLite/PostgreSQL difference; ``schema`` the tables;
``migrate`` opens stores at the right revision.
"""
