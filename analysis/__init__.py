"""What a run did: the record of a run, its metrics and the formation's shape in turns."""
