//! The dashboard's files as the server serves them: `/` is the page (or, in a binary built
//! without `web/dist`, a page saying how to build it), assets carry their content type and an
//! ETag the browser revalidates, and API paths stay problem+json.

mod common;

use common::Server;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_is_served_at_the_root_with_revalidation() {
    let s = Server::start(1).await;
    let index = s.get("/").await;
    assert_eq!(index.status(), 200);
    assert_eq!(index.headers()["content-type"], "text/html; charset=utf-8");
    let html = index.text().await.unwrap();
    match html.split("src=\"/assets/").nth(1) {
        Some(rest) => {
            // Built in: the script is served with its type and an ETag.
            let script = format!("/assets/{}", rest.split('"').next().unwrap());
            let r = s.get(&script).await;
            assert_eq!(r.status(), 200);
            assert_eq!(
                r.headers()["content-type"],
                "text/javascript; charset=utf-8"
            );
            assert_eq!(r.headers()["cache-control"], "no-cache");
            let etag = r.headers()["etag"].to_str().unwrap().to_string();
            assert!(!r.bytes().await.unwrap().is_empty());
            let again = s
                .http
                .get(s.url(&script))
                .header("if-none-match", &etag)
                .send()
                .await
                .unwrap();
            assert_eq!(again.status(), 304);
        }
        // A binary built without the dashboard says how to get it.
        None => assert!(html.contains("make run"), "{html}"),
    }
    for path in ["/assets/none.js", "/api/v1/none", "/nothing"] {
        let r = s.get(path).await;
        assert_eq!(r.status(), 404, "{path}");
        assert_eq!(r.headers()["content-type"], "application/problem+json");
    }
    s.stop().await;
}
