"""Legacy codecs (installed as ``rpdstore.importers``); they never touch the database."""
