"""The reproduction of the report: the output folder (:mod:`.folder`), the comparison
with the whole-motion optimum (:mod:`.comparison`), the report's findings as checks
(:mod:`.findings`), figures and video (:mod:`.figures`), the tables and the HTML page
(:mod:`.pages`), and the one call that makes all of it (:mod:`.reproduce`)."""
