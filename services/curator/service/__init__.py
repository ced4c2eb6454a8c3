"""The curator's logic: functions over a session, called by the routes and the worker."""
