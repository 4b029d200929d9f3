"""Running simulations: one run in this process on either engine (:func:`.simulate.simulate`),
many in isolated worker processes (:mod:`.runner`), and a campaign of scenarios x controllers
into one folder with its ``summary.json`` (:mod:`.campaign`)."""
