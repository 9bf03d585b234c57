"""Problems shipped with amorsyn."""
