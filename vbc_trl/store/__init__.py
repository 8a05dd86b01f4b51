"""The ground floor every other room stands on, the standard library only: the option lists
and the check of every single option value (``options``), files written whole or not at all
(``files``), and a checkpoint as an archive of plain data: what it may hold
(``archive_layout``), its integrity record and its optional signature
(``checkpoint_archive``, ``signing``)."""
